#!/usr/bin/env bash
# Build tf2_msgs (tools/tf2_msgs: the two messages of ROS 2 Jazzy's package, same type
# hash) into a virtual environment that took ROS from PyPI, which has no tf2_msgs, so that
# rps-force-monitor publishes /tf there. A ROS installation has the real package: there
# this is not needed.
#
#   scripts/build_tf2_msgs.sh [VENV]     (default: the active one, $VIRTUAL_ENV)
#
# Nothing to do, in a fraction of a second, when the environment imports tf2_msgs already.
# Otherwise it installs the build-only wheels (tools/tf2_msgs/requirements.txt), then
# configures, builds and installs the package with cmake (about 20 s on 2 cores; 0.9 MB).
# The environment is the ament prefix: libraries in VENV/lib, CMake configurations in
# VENV/share/<package>/cmake, the resource index in VENV/share/ament_index. The ROS wheels'
# .pth start-up sets LD_LIBRARY_PATH, so nothing needs sourcing to use it afterwards.
#
# Exit status: 0 when tf2_msgs imports (built now or before); 1 when it cannot be built
# here (no C/C++ compiler, no cmake, a failed step), with one line on stderr saying why.
# That line is also written to VENV/tf2_msgs-unavailable, which the /tf tests give as
# their reason to skip; a build that succeeds removes it.
set -uo pipefail
ROOT="$(cd "${BASH_SOURCE[0]%/*}/.." && pwd)"
VENV="$(cd "${1:-${VIRTUAL_ENV:-}}" 2>/dev/null && pwd)" || VENV=''
if [ -z "$VENV" ] || [ ! -x "$VENV/bin/python" ]; then
    echo "build_tf2_msgs: no virtual environment (give its folder, or activate it)" >&2
    exit 1
fi
PYTHON="$VENV/bin/python"
MARK="$VENV/tf2_msgs-unavailable"

imports() {  # the message class and its C type support both load (from /, not the source)
    (cd / && "$PYTHON" -c 'from tf2_msgs.msg import TFMessage
TFMessage.__class__.__import_type_support__()' >/dev/null 2>&1)
}
unavailable() {  # unavailable REASON: say it once, leave it for the tests
    echo "tf2_msgs is not built, so /tf is not published or tested: $1" >&2
    echo "$1" >"$MARK"
    exit 1
}

if imports; then
    rm -f "$MARK"
    exit 0
fi
for tool in cmake cc c++; do
    command -v "$tool" >/dev/null || unavailable "no '$tool' on PATH (it needs cmake and gcc)"
done
WORK="$(mktemp -d "${TMPDIR:-/tmp}/tf2_msgs_build.XXXXXX")"
trap 'rm -rf "$WORK"' EXIT
LOG="$WORK/build.log"
step() {  # step NAME COMMAND...: run it into the log; on failure keep the log, say where
    if ! "${@:2}" >>"$LOG" 2>&1; then
        cp "$LOG" "$VENV/tf2_msgs-build.log"
        unavailable "$1 failed (log: $VENV/tf2_msgs-build.log)"
    fi
}
start=$SECONDS
echo "building tf2_msgs into $VENV (PyPI has none; once: the build wheels, then about 20 s)" >&2
if [ -x "$VENV/bin/uv" ]; then  # scripts/venv.sh put it there: seconds, not pip's ten
    step 'installing the build wheels (uv)' "$VENV/bin/uv" pip install --quiet --compile-bytecode \
        --python "$PYTHON" -r "$ROOT/tools/tf2_msgs/requirements.txt"
else
    step 'installing the build wheels (pip)' "$PYTHON" -m pip install --quiet \
        --disable-pip-version-check --upgrade-strategy only-if-needed \
        -r "$ROOT/tools/tf2_msgs/requirements.txt"
fi
wheels=$((SECONDS - start))
export AMENT_PREFIX_PATH="$VENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
step 'cmake configure' cmake -S "$ROOT/tools/tf2_msgs" -B "$WORK/build" \
    -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF \
    -DCMAKE_PREFIX_PATH="$VENV" -DCMAKE_INSTALL_PREFIX="$VENV" \
    -DPython3_EXECUTABLE="$PYTHON"
step 'cmake build' cmake --build "$WORK/build" --parallel 2
step 'cmake install' cmake --install "$WORK/build"
imports || unavailable "built and installed, but tf2_msgs.msg does not import in $VENV"
rm -f "$MARK" "$VENV/tf2_msgs-build.log"
echo "tf2_msgs built into $VENV in $((SECONDS - start)) s (the wheels $wheels s)" >&2
