#!/usr/bin/env bash
# Build vision_msgs (no PyPI wheel exists) from third_party_msgs/vision_msgs into a venv prefix,
# with the ament_cmake + rosidl toolchain that `make setup` pip-installs. Does nothing when
# `import vision_msgs.msg` already works (a real Jazzy install, or a previous build).
set -euo pipefail
venv=${1:?usage: build_vision_msgs.sh VENV_DIR}
venv=$(cd "$venv" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
py="$venv/bin/python"

if "$py" -c "import vision_msgs.msg" 2>/dev/null; then
  exit 0
fi

# The message wheels' exported cmake files name the wheel builder's Python and numpy include
# paths; point them at this venv's, or cmake's generate step fails.
py_include=$("$py" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
np_include=$("$py" -c "import numpy; print(numpy.get_include())")
{ grep -rlE "/opt/python/cp3[0-9]+-cp3[0-9]+" "$venv"/share/*/cmake/ 2>/dev/null || true; } | while read -r f; do
  sed -i -E \
    -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/lib/python3\.[0-9]+/site-packages/numpy/_core/include#${np_include}#g" \
    -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/include/python3\.[0-9]+#${py_include}#g" "$f"
done

build=$(mktemp -d)
trap 'rm -rf "$build"' EXIT
export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"
cmake -S "$here/third_party_msgs/vision_msgs" -B "$build" \
  -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
  -DPython3_EXECUTABLE="$py" -DPYTHON_EXECUTABLE="$py" \
  -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > "$build/cmake.log" 2>&1 || { tail -40 "$build/cmake.log"; exit 1; }
cmake --build "$build" -j "$(nproc)" > "$build/build.log" 2>&1 || { tail -40 "$build/build.log"; exit 1; }
cmake --install "$build" > "$build/install.log" 2>&1 || { tail -40 "$build/install.log"; exit 1; }
"$py" -c "import vision_msgs.msg" || { echo "vision_msgs built but does not import" >&2; exit 1; }
