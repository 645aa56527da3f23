#!/usr/bin/env bash
# Run a command so that DDS cannot leave this machine:
#  * inside a private network namespace (unshare -n) with only loopback, brought up;
#  * with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_LOG_DIR in a temp dir, and a ROS_DOMAIN_ID.
# Every process that calls rclpy.init() in tests, CI, benchmarks and demos runs under this.
set -euo pipefail
if [ "${APO_NETNS:-}" != "1" ]; then
  export APO_NETNS=1
  if unshare -n true 2>/dev/null; then exec unshare -n "$0" "$@"; fi
  if unshare -rn true 2>/dev/null; then exec unshare -rn "$0" "$@"; fi
  echo "netns.sh: cannot create a private network namespace (unshare -n); refusing to run DDS on the real network" >&2
  exit 1
fi
ip link set lo up
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_LOG_DIR="${ROS_LOG_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/apo_roslog.XXXXXX")}"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 100 ))}"
unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
exec "$@"
