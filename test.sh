#!/usr/bin/env bash
# The whole suite: set up where needed, build, then lint (ruff), types (mypy),
# unit, integration and end-to-end tests against the installed workspace.
# Extra arguments go to pytest (e.g. ./test.sh -k road -x).
set -euo pipefail
cd "$(dirname "$0")"
source scripts/env.sh
# The reference circuit simulator for the power-chain tests (Debian package).
if ! command -v ngspice >/dev/null 2>&1; then
    echo "[setup] installing ngspice" >&2
    if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
    { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq ngspice; } \
        >log/apt-ngspice.txt 2>&1 || { cat log/apt-ngspice.txt >&2; echo "error: could not install ngspice" >&2; exit 1; }
fi
export CI="${CI:-1}"            # keeps Rerun's analytics off
export MPLBACKEND=Agg
# A domain of its own per run, so that concurrent runs cannot hear each other.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 100) + 1 ))}"
echo "[lint] ruff" >&2
ruff check src tests
ruff format --check src tests
echo "[types] mypy" >&2
mypy src/regen_graph/regen_graph src/road_profile_node/road_profile_node src/quarter_car_node/quarter_car_node \
    src/harvest_controller/harvest_controller src/boost_converter_node/boost_converter_node \
    src/regen_suspension/regen_suspension
echo "[tests] pytest" >&2
exec python -m pytest "$@"
