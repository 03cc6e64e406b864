# Sourced by scripts/demo and scripts/test: create the project's virtual environment in
# .venv (or $RPS_VENV) and install the package into it, non-editable -- an editable
# install would drop the ROS data files (ament index marker, package.xml, config).
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${RPS_VENV:-$ROOT/.venv}"
PYTHON="${PYTHON:-python3}"
ensure_venv() {  # ensure_venv EXTRAS
    if [ ! -x "$VENV/bin/python" ]; then
        echo "creating virtual environment $VENV" >&2
        "$PYTHON" -m venv "$VENV"
    fi
    _install "$ROOT[$1]"
    # Rebuild from the working tree every time: an installer would skip an unchanged version.
    _reinstall "$ROOT"
    # Compile every command's kernels into their cache once per change of the package
    # (tens of seconds; a second with the cache warm), so that no command or test pays
    # for it later. From /: python would import the source tree in the current folder
    # instead of the installed package, and the cache is keyed by the source file.
    (cd / && "$VENV/bin/python" -m rps_force_monitor.warm)
}
ensure_tf2_msgs() {  # build tf2_msgs into the environment unless it imports (/tf)
    # PyPI has no tf2_msgs; without it the node publishes no /tf and the /tf tests skip,
    # with the one line the script prints as their reason. Never a failure of the rest.
    "$ROOT/scripts/build_tf2_msgs.sh" "$VENV" || true
}
_uv() {  # the environment's uv, installed into it once from PyPI; false where it cannot be
    # uv installs the same wheels as pip from the same index, in seconds where pip takes
    # minutes. RPS_INSTALLER=pip keeps to pip. --compile-bytecode, as pip does: where
    # PYTHONDONTWRITEBYTECODE is set, nothing else would, and every command would compile
    # Numba's and NumPy's sources at every start (2.5 s a start instead of 1).
    [ "${RPS_INSTALLER:-uv}" = uv ] || return 1
    [ -x "$VENV/bin/uv" ] || _pip install uv || return 1
    [ -x "$VENV/bin/uv" ]
}
_install() {  # _install REQUIREMENT...: into $VENV, what is missing, quietly
    if _uv; then
        "$VENV/bin/uv" pip install --quiet --compile-bytecode --python "$VENV/bin/python" "$@"
    else
        _pip install --upgrade-strategy only-if-needed "$@"
    fi
}
_reinstall() {  # _reinstall PROJECT_FOLDER: build it afresh and install it without its deps
    if _uv; then  # refreshed: uv would reuse its wheel of an unchanged setup.py
        "$VENV/bin/uv" pip install --quiet --compile-bytecode --python "$VENV/bin/python" \
            --no-deps --reinstall \
            --refresh-package rps-force-monitor "$1"
    else
        _pip install --no-deps --force-reinstall "$1"
    fi
}
_pip() {  # quiet pip; drop the warnings about absent local index folders some hosts configure
    "$VENV/bin/python" -m pip --quiet --disable-pip-version-check "$@" 2>&1 \
        | { grep -v "^WARNING: Location 'file:" || true; } >&2
}
# docs/interfaces.md: every ROS 2 process stays on this host, in a domain of its own run.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( ($$ % 90) + 10 ))}"
