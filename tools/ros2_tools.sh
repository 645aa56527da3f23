#!/usr/bin/env bash
# Set up the real ROS 2 command-line tools (ros2 launch, run, node, topic, param, service,
# lifecycle, pkg, interface, action) next to .venv, from their jazzy sources - they are not on
# PyPI. Nothing fetched is committed: the sources are a folder given here (fetched once, see
# docs/nodes.md#the-real-ros-2-tools), copied into the environment and built there.
#
#   tools/ros2_tools.sh SOURCES [DEST]
#
# SOURCES holds the jazzy branches of launch, launch_ros, ros2cli, rosidl_runtime_py and
# rcl_interfaces, one folder each (e.g. `git clone -b jazzy https://github.com/ros2/launch
# SOURCES/launch`). DEST (default: .ros2tools beside .venv, ignored by git) gets
#   venv/     a copy of .venv (the pinned ros-jazzy wheels) with the tools and the ament/rosidl
#             wheels that build message packages (tools/ros2_tools.txt), apo_ros not installed in it
#   src/      the copied sources (their builds stay there)
#   ws/       a colcon workspace as a ROS user has one: composition_interfaces (launch_ros needs
#             it; a message package, not on PyPI) and apo_ros (a link to this repository)
#   setup.bash  source it: the tools on PATH, the workspace and the venv on AMENT_PREFIX_PATH
# About 2-3 minutes on 2 cores (most of it building composition_interfaces). Run again after a
# change to apo_ros to rebuild it in ws/ (the rest is kept unless --fresh is given first).
# The test suite finds DEST (or $APO_ROS2_TOOLS) and runs test/test_ros2_tools.py with it.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
fresh=0
if [ "${1:-}" = "--fresh" ]; then fresh=1; shift; fi
[ $# -ge 1 ] || { sed -n '2,21p' "$0" >&2; exit 2; }
SRC=$(cd "$1" && pwd)
DEST=${2:-$ROOT/.ros2tools}
mkdir -p "$DEST"
DEST=$(cd "$DEST" && pwd)
V=$DEST/venv
PACKAGES="launch/launch launch/launch_xml launch/launch_yaml launch_ros/launch_ros launch_ros/ros2launch
  ros2cli/ros2cli ros2cli/ros2node ros2cli/ros2topic ros2cli/ros2param ros2cli/ros2service ros2cli/ros2lifecycle
  ros2cli/ros2run ros2cli/ros2pkg ros2cli/ros2interface ros2cli/ros2action rosidl_runtime_py"
for p in $PACKAGES rcl_interfaces/composition_interfaces; do
  [ -f "$SRC/$p/package.xml" ] || { echo "ros2_tools.sh: $SRC/$p/package.xml not found: SOURCES needs the jazzy" \
    "branches of launch, launch_ros, ros2cli, rosidl_runtime_py, rcl_interfaces (docs/nodes.md#the-real-ros-2-tools)" >&2
    exit 2; }
done
tools/setup.sh
pip() { "$V/bin/python" -m pip --disable-pip-version-check "$@"; }

if [ "$fresh" = 1 ] || [ ! -f "$DEST/.tools_installed" ] || [ .venv/.apo_installed -nt "$DEST/.tools_installed" ] \
   || [ tools/ros2_tools.txt -nt "$DEST/.tools_installed" ]; then
  echo "ros2_tools.sh: $V: a copy of .venv" >&2
  rm -rf "$V" "$DEST/src" "$DEST/ws" "$DEST/.tools_installed"
  cp -a .venv "$V"
  # the copy's scripts name .venv's interpreter: name its own
  for f in "$V"/bin/*; do
    if [ -f "$f" ] && head -c 2 "$f" | grep -q '#!'; then sed -i "1s|^#!$ROOT/.venv/bin/python|#!$V/bin/python|" "$f"; fi
  done
  sed -i "s|$ROOT/.venv|$V|g" "$V"/bin/activate*
  pip uninstall --quiet -y apo_ros  # the workspace's install is the one ros2 run / launch find
  echo "ros2_tools.sh: the wheels the tools and a message package build need (tools/ros2_tools.txt)" >&2
  pip install --quiet -r tools/ros2_tools.txt -c constraints.txt
  echo "ros2_tools.sh: launch, launch_ros, ros2cli, rosidl_runtime_py from $SRC" >&2
  mkdir -p "$DEST/src"
  for p in $PACKAGES; do
    mkdir -p "$DEST/src/$(dirname "$p")"
    cp -a "$SRC/$p" "$DEST/src/$p"
  done
  (cd "$DEST/src" && pip install --quiet --no-deps --no-build-isolation $(for p in $PACKAGES; do echo "./$p"; done))
  # the wheels' CMake exports name the paths of the machine they were built on: this Python's own
  inc=$("$V/bin/python" -c "import sysconfig; print(sysconfig.get_paths()['include'])")
  np=$("$V/bin/python" -c "import numpy; print(numpy.get_include())")
  grep -rl --include='*.cmake' /opt/python/cp311-cp311 "$V/share" | while read -r f; do
    sed -i -e "s|/opt/python/cp311-cp311/include/python3.11|$inc|g" \
           -e "s|/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include|$np|g" "$f"
  done
  mkdir -p "$DEST/ws/src"
  cp -a "$SRC/rcl_interfaces/composition_interfaces" "$DEST/ws/src/composition_interfaces"
  touch "$DEST/.tools_installed"
fi

echo "ros2_tools.sh: colcon build in $DEST/ws (composition_interfaces, apo_ros)" >&2
ln -sfn "$ROOT" "$DEST/ws/src/apo_ros"
(cd "$DEST/ws" && PATH="$V/bin:$PATH" AMENT_PREFIX_PATH="$V" CMAKE_PREFIX_PATH="$V" \
  "$V/bin/colcon" build --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE="$V/bin/python" > "$DEST/build.log" 2>&1) \
  || { tail -30 "$DEST/build.log" >&2; echo "ros2_tools.sh: colcon build failed ($DEST/build.log)" >&2; exit 1; }

cat > "$DEST/setup.bash" <<EOF
# the real ROS 2 tools beside apo_ros's venv (written by tools/ros2_tools.sh)
export PATH="$V/bin:\$PATH"
source "$DEST/ws/install/setup.bash"
export AMENT_PREFIX_PATH="\$AMENT_PREFIX_PATH:$V"  # the ros-jazzy wheels (std_msgs, ...)
EOF
# a first command through the network rule
exes=$(tools/netns.sh --private bash -c "source '$DEST/setup.bash' && ros2 pkg executables apo_ros")
echo "ros2_tools.sh: ros2 pkg executables apo_ros: $(echo "$exes" | wc -l) executables ($(echo $exes | cut -c1-60) ...)" >&2
echo "ros2_tools.sh: ready: source $DEST/setup.bash (every ros2 command through tools/netns.sh)" >&2
