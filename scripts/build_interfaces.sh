#!/usr/bin/env bash
# Build the interface packages that have no PyPI wheel into a venv prefix, with the ament_cmake +
# rosidl toolchain that `make setup` pip-installs: vision_msgs (third_party_msgs/vision_msgs; skipped
# when its Detection3DArray already imports, e.g. on a real Jazzy install; an older venv build without
# the 3-D messages is rebuilt), tf2_msgs (third_party_msgs/tf2_msgs, /tf and /tf_static; skipped when
# `import tf2_msgs.msg` works) and this repository's cnn_fct_tracker_msgs (rebuilt whenever its
# definitions change).
set -euo pipefail
venv=${1:?usage: build_interfaces.sh VENV_DIR}
venv=$(cd "$venv" && pwd)
here=$(cd "$(dirname "$0")/.." && pwd)
py="$venv/bin/python"

# The message wheels' exported cmake files name the wheel builder's Python and numpy include
# paths; point them at this venv's, or cmake's generate step fails.
py_include=$("$py" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
np_include=$("$py" -c "import numpy; print(numpy.get_include())")
{ grep -rlE "/opt/python/cp3[0-9]+-cp3[0-9]+" "$venv"/share/*/cmake/ 2>/dev/null || true; } | while read -r f; do
  sed -i -E \
    -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/lib/python3\.[0-9]+/site-packages/numpy/_core/include#${np_include}#g" \
    -e "s#/opt/python/cp3[0-9]+-cp3[0-9]+/include/python3\.[0-9]+#${py_include}#g" "$f"
done

export PATH="$venv/bin:$PATH"
export AMENT_PREFIX_PATH="$venv${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}"

# build NAME SOURCE_DIR: configure, build and install one ament_cmake interface package into the venv.
build() {
  local name=$1 source=$2 build
  build=$(mktemp -d)
  cmake -S "$source" -B "$build" \
    -DCMAKE_INSTALL_PREFIX="$venv" -DCMAKE_PREFIX_PATH="$venv" \
    -DPython3_EXECUTABLE="$py" -DPYTHON_EXECUTABLE="$py" \
    -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release > "$build/cmake.log" 2>&1 || { tail -40 "$build/cmake.log"; exit 1; }
  cmake --build "$build" -j "$(nproc)" > "$build/build.log" 2>&1 || { tail -40 "$build/build.log"; exit 1; }
  cmake --install "$build" > "$build/install.log" 2>&1 || { tail -40 "$build/install.log"; exit 1; }
  rm -rf "$build"
  "$py" -c "import $name.msg" || { echo "$name built but does not import" >&2; exit 1; }
}

if ! "$py" -c "from vision_msgs.msg import Detection3DArray" 2>/dev/null; then
  build vision_msgs "$here/third_party_msgs/vision_msgs"
fi
if ! "$py" -c "import tf2_msgs.msg" 2>/dev/null; then
  build tf2_msgs "$here/third_party_msgs/tf2_msgs"
fi
# Ours is rebuilt when its definitions change (the stamp holds their hash), not only when it is missing.
digest=$(cat "$here"/cnn_fct_tracker_msgs/msg/*.msg "$here"/cnn_fct_tracker_msgs/CMakeLists.txt | sha256sum | cut -c1-16)
stamp="$venv/share/cnn_fct_tracker_msgs/.built-$digest"
if [ ! -e "$stamp" ] || ! "$py" -c "import cnn_fct_tracker_msgs.msg" 2>/dev/null; then
  build cnn_fct_tracker_msgs "$here/cnn_fct_tracker_msgs"
  rm -f "$venv"/share/cnn_fct_tracker_msgs/.built-*
  touch "$stamp"
fi
