#!/usr/bin/env bash
# Run a command so that DDS cannot leave this machine, in a network namespace with only loopback
# (brought up) and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, ROS_LOG_DIR in a temp dir.
#
#   tools/netns.sh CMD...            the shared namespace: every plain call, from any terminal, joins
#                                    the same persistent namespace ($APO_NETNS_NAME, default apo_ros,
#                                    created on first use with `ip netns add`) and the same
#                                    ROS_DOMAIN_ID ($ROS_DOMAIN_ID, default 42): one ROS graph.
#   tools/netns.sh --private CMD...  a private namespace of its own (unshare -n) and its own domain id:
#                                    the test suite, benchmarks and the demo, so runs never meet.
#   tools/netns.sh --delete          remove the shared namespace (nothing may be running in it).
#
# Every process that calls rclpy.init() in tests, CI, benchmarks and demos runs under this.
set -euo pipefail
name="${APO_NETNS_NAME:-apo_ros}"

env_and_exec() {
  ip link set lo up
  export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  export ROS_LOG_DIR="${ROS_LOG_DIR:-$(mktemp -d "${TMPDIR:-/tmp}/apo_roslog.XXXXXX")}"
  unset _ROS_WHEELS_BOOTSTRAP_COMPLETE
  exec "$@"
}

case "${1:-}" in
  -h|--help)
    sed -n '2,13p' "$0" | sed 's/^# \{0,1\}//'
    exit 0 ;;
  --delete)
    ip netns delete "$name" 2>/dev/null && echo "netns.sh: deleted network namespace $name" >&2 || true
    exit 0 ;;
  --private)
    shift
    if [ "${APO_NETNS:-}" != "private" ]; then
      export APO_NETNS=private
      if unshare -n true 2>/dev/null; then exec unshare -n "$0" --private "$@"; fi
      if unshare -rn true 2>/dev/null; then exec unshare -rn "$0" --private "$@"; fi
      echo "netns.sh: cannot create a private network namespace (unshare -n); refusing to run DDS on the real network" >&2
      exit 1
    fi
    export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( $$ % 100 + 100 ))}"
    env_and_exec "$@" ;;
esac

[ $# -gt 0 ] || { echo "usage: tools/netns.sh [--private] CMD... | --delete" >&2; exit 2; }
if [ "${APO_NETNS:-}" = "shared:$name" ]; then  # already inside it (a script that calls us again)
  env_and_exec "$@"
fi
if ! ip netns list 2>/dev/null | grep -qw "^$name"; then
  if ! ip netns add "$name" 2>/dev/null; then
    if ! ip netns list 2>/dev/null | grep -qw "^$name"; then  # not lost a race with another terminal
      echo "netns.sh: cannot create the shared network namespace '$name' (ip netns add needs root);" \
           "use tools/netns.sh --private CMD for a namespace of this command's own" >&2
      exit 1
    fi
  fi
  ip netns exec "$name" ip link set lo up
  echo "netns.sh: created the shared network namespace $name (loopback only; tools/netns.sh --delete removes it)" >&2
fi
export APO_NETNS="shared:$name"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-42}"
exec ip netns exec "$name" "$0" "$@"
