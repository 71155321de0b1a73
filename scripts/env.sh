# shellcheck shell=bash
# Sourced by run.sh and test.sh: creates the Python environment where it is missing,
# builds the colcon workspace when its sources changed, and sources the install space.
# Re-running when nothing changed costs a few seconds (two hash checks).
set -euo pipefail

REGEN_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${REGEN_VENV:-$REGEN_ROOT/.venv}"

regen_find_python() {
    # ROS 2 Jazzy's PyPI wheels exist for CPython 3.11, 3.12 and 3.13 (3.12 is Jazzy's own).
    local cand
    for cand in ${REGEN_PYTHON:-} python3.12 python3.11 python3.13 python3; do
        if command -v "$cand" >/dev/null 2>&1 &&
            "$cand" -c 'import sys, venv; sys.exit(not ((3, 11) <= sys.version_info[:2] <= (3, 13)))' \
                >/dev/null 2>&1; then
            echo "$cand"
            return 0
        fi
    done
    echo "error: no usable CPython 3.11, 3.12 or 3.13 with the venv module was found." >&2
    echo "       ROS 2 Jazzy's PyPI wheels exist only for those versions; install one" >&2
    echo "       (Debian/Ubuntu: apt-get install python3.12 python3.12-venv) or set REGEN_PYTHON." >&2
    return 1
}

regen_hash() { # hash of the given files' contents and names, stable across clones
    (cd "$REGEN_ROOT" && find "$@" -type f -not -path '*/__pycache__/*' -print0 | sort -z |
        xargs -0 sha256sum) | sha256sum | cut -d' ' -f1
}

regen_setup_venv() {
    local py want have
    py="$(regen_find_python)"
    want="$("$py" -c 'import sys; print(sys.version.split()[0])')-$(regen_hash requirements.txt)"
    have="$(cat "$VENV/.regen_stamp" 2>/dev/null || true)"
    if [ "$want" != "$have" ]; then
        echo "[setup] creating the Python environment in $VENV with $py" >&2
        rm -rf "$VENV"
        "$py" -m venv "$VENV"
        # pip's notes about unreachable local package mirrors are noise here; errors still show.
        "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
            -r "$REGEN_ROOT/requirements.txt" 2>&1 | grep -v '^WARNING: Location' >&2 || true
        "$VENV/bin/python" -c 'import rclpy, numpy, scipy, mcap, rerun, matplotlib, colcon_core' || {
            echo "error: the Python environment in $VENV is incomplete (pip output above)" >&2
            return 1
        }
        echo "$want" >"$VENV/.regen_stamp"
    fi
    # shellcheck disable=SC1091
    source "$VENV/bin/activate"
}

regen_build() {
    local want have
    want="$(regen_hash src)"
    have="$(cat "$REGEN_ROOT/install/.regen_stamp" 2>/dev/null || true)"
    # One build at a time per tree: concurrent runs would write the same install space.
    exec 9>"$REGEN_ROOT/log/.build.lock"
    flock 9
    have="$(cat "$REGEN_ROOT/install/.regen_stamp" 2>/dev/null || true)"
    if [ "$want" != "$have" ] || [ ! -f "$REGEN_ROOT/install/setup.bash" ]; then
        echo "[setup] colcon build" >&2
        (cd "$REGEN_ROOT" && colcon --log-base log build --base-paths src \
            --event-handlers console_cohesion- summary- status- >log/colcon-build.txt 2>&1) || {
            cat "$REGEN_ROOT/log/colcon-build.txt" >&2
            echo "error: colcon build failed (log above, also in log/colcon-build.txt)" >&2
            return 1
        }
        echo "$want" >"$REGEN_ROOT/install/.regen_stamp"
    fi
    flock -u 9
    # colcon's setup scripts read unset variables.
    set +u
    # shellcheck disable=SC1091
    source "$REGEN_ROOT/install/setup.bash"
    set -u
}

regen_warm_kernels() {
    # numba compiles the closed-loop kernels once per install and caches them next to the
    # installed modules; warm them after a build so that no run pays it (it says so when it
    # compiles, and is silent when every kernel loads from the cache).
    local want have
    want="$(cat "$REGEN_ROOT/install/.regen_stamp")"
    have="$(cat "$REGEN_ROOT/install/.kernels_stamp" 2>/dev/null || true)"
    if [ "$want" != "$have" ]; then
        python -m regen_suspension.warm_kernels || {
            echo "error: the numerical kernels did not compile (output above)" >&2
            return 1
        }
        echo "$want" >"$REGEN_ROOT/install/.kernels_stamp"
    fi
}

mkdir -p "$REGEN_ROOT/log"
regen_setup_venv
regen_build
regen_warm_kernels
# DDS stays on this host unless the user chose otherwise.
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
