#!/usr/bin/env bash
# Every benchmark, one after the other (about 2 h: the soak alone is 10 min, generating the long bags once 25,
# montecarlo's 1000 + 1000 runs 25). Results go to
# bench/results/<name>.{json,md}. ROS benchmarks run inside the private network namespace.
set -euo pipefail
cd "$(dirname "$0")/.."
tools/setup.sh
py=.venv/bin/python
tools/netns.sh --private $py bench/latency.py --executor events single --discretization vertex exact
tools/netns.sh --private $py bench/latency.py --view --repeats 6 --seconds 8
tools/netns.sh --private $py bench/max_rate.py
$py bench/offline_throughput.py
$py bench/design_scaling.py
$py bench/tradeoff.py
$py bench/spec_front.py
$py bench/spec_design_time.py
$py bench/spec_check.py  # 2 x 10 fault-free hours: about 30 min
tools/netns.sh --private $py bench/soak.py
tools/netns.sh --private $py bench/long_bags.py  # generates /tmp/apo_long/l10, l60 first (about 25 min once)
$py bench/offline_equality.py  # the 10-minute bag of long_bags.py
$py bench/readers.py  # the same bag and a crashed copy of it: the MCAP readers side by side
tools/netns.sh --private $py bench/flood.py
$py bench/pairing_window.py
tools/netns.sh --private $py bench/burst_depth.py
tools/netns.sh --private $py bench/burst_memory.py
tools/netns.sh --private $py bench/burst_memory.py --variants shipped heap trim --name burst_memory_alloc
$py bench/design_limits.py
$py bench/any_plant.py
tools/netns.sh --private $py bench/batch.py
tools/netns.sh --private $py bench/montecarlo.py --runs 1000 --runs-1 1000
tools/netns.sh --private $py bench/sources.py  # writes /tmp/apo_sources (20 s and 10 min rig bags) first
