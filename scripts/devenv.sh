# shellcheck shell=bash
# For developers: `source scripts/devenv.sh` activates the environment and puts the
# packages' *sources* on PYTHONPATH, so pure-core code can be tested without a rebuild.
# The README's commands (run.sh, test.sh) always test the installed workspace instead.
_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$_root/.venv/bin/activate"
for _p in "$_root"/src/*/; do PYTHONPATH="${_p%/}:${PYTHONPATH:-}"; done
export PYTHONPATH
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export CI="${CI:-1}"  # keeps Rerun's analytics off
unset _root _p
