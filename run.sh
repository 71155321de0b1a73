#!/usr/bin/env bash
# The main job: set up where needed, build, and run the default scenario end to end.
# Extra arguments go to `simulate` (see `./run.sh --help`).
set -euo pipefail
cd "$(dirname "$0")"
source scripts/env.sh
exec simulate --params-file config/scenario_default.yaml --out results/default "$@"
