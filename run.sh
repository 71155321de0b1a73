#!/usr/bin/env bash
# The main job: set up where needed, build, and run the default scenario end to end.
# Extra arguments go to `simulate` (see `./run.sh --help`).
set -euo pipefail
cd "$(dirname "$0")"
source scripts/env.sh
exec install/regen_suspension/lib/regen_suspension/simulate --out results/default "$@"
