# apo_ros observer: the node's own parameters, each with its default. Generated from
# apo_ros/ros/params.py (python -m apo_ros.ros.params --write); a test keeps them equal.
#
#   ros2 run apo_ros observer --ros-args --params-file GAINS.yaml --params-file config/observer_node.yaml
#
# The gains (matrices, dims, labels) are in the gains file `design` writes (docs/formats.md);
# so are its run-time settings, listed at the end of this file as comments with their
# defaults (they apply when the gains file leaves them out; -p name:=value overrides).
/**:
  ros__parameters:
    # a gains file to load instead of the gains given as parameters; set on the running node, it swaps the gains at a sample boundary (validated first, same topics; on any error the old ones keep running). Default ''. Live.
    gains_file: ''
    # run as a managed (lifecycle) node: configure, activate, deactivate, cleanup, shutdown. Default false.
    lifecycle: false
    # a sources file (docs/formats.md#sources-file): every input, output and theta of the model from the robot's own topics, any message type and field, at their own rates; '' = the JointState contract (u, y, theta in the node's namespace). Default ''.
    sources_file: ''
    # without a complete sample for this long the status is STALE [s]. Default 0.5. Live.
    stale_after: 0.5
    # 'events' (EventsExecutor in our own loop: zero drops up to 4 kHz here) or 'single' (SingleThreadedExecutor: up to 2 kHz, higher latency). Default 'events'.
    executor: 'events'
    sources:
      # QoS reliability of the source subscriptions: 'best_effort' (receives from reliable and best-effort publishers alike, as sensor drivers often are) or 'reliable' (only from reliable ones, lost messages repaired). Default 'best_effort'.
      reliability: 'best_effort'
    pairing:
      # per input topic, its stamps waiting for the other topics; one more drops the one farthest from their newest stamp (the oldest when a topic falls silent, the newest when one floods or runs ahead); 16384 is 16 s at 1 kHz, as long as qos.depth keeps messages [stamps]. Default 16384. Live.
      max_pending: 16384
    diagnostics:
      # /diagnostics is published on every change and at least this often; a WARN/ERROR change is held back when one of that level went out less than this long ago (the next status counts them as 'repeated') [s]. Default 0.5. Live.
      period: 0.5
      # an input anomaly keeps the status at WARN/ERROR for this long [s]. Default 1.0. Live.
      hold: 1.0
    messages:
      # an input message larger than this is dropped before it is decoded (counted as 'oversized'); 0: from the gains' dims (4 x a full JointState of that size + 4096); with a sources file, 1 MiB [bytes]. Default 0.
      max_bytes: 0
    qos:
      # KEEP_LAST depth of the subscriptions to u, y, theta and of the output publishers: the messages the middleware keeps per topic while the observer is behind, and a writer keeps to repair what the transport dropped (depth / rate seconds: 16384 is 16 s at 1 kHz; config/fastdds_observer.xml lets Fast DDS keep that many, its own limits keep 5000); give the publishers of u, y, theta the same (plant: qos.depth) and a short heartbeat (config/fastdds_plant.xml). Memory: up to this many messages per input topic, of whatever size arrives - a count, not bytes (docs/nodes.md, oversized messages; bench/burst_memory.py) [messages]. Default 16384.
      depth: 16384
    graph:
      # how often the observer looks for other nodes publishing on its output topics (ERROR naming them) [s]. Default 1.0.
      check_period: 1.0
    # From the gains file:
    #   observer.discretization (string, default 'vertex'): 'vertex' (blended per-vertex ZOH, fast) or 'exact' (one matrix exponential per sample)
    #   observer.reset_after (double, default 1.0) [s]: a longer gap between samples restarts the observer
    #   observer.verified_rate (double, default 0.0) [Hz]: the sample rate design verified the discrete observer at (0: not recorded); slower stamps are a WARN
    #   observer.min_rate (double, default 0.0) [Hz]: the lowest sample rate the observer is certified stable from (0: not recorded)
    #   detection.threshold (double[], default []) [input units]: one per fault channel: a flag rises when the filtered f_hat exceeds it; none: no flags
    #   detection.release_ratio (double, default 0.5): a flag may fall once |eps| < release_ratio * threshold ...
    #   detection.hold_time (double, default 0.3) [s]: ... for this long without interruption
    #   detection.filter_tau (double, default 0.002) [s]: time constant of the low-pass from f_hat to eps (0: none)
    #   detection.warmup (double, default 1.0) [s]: after a (re)start no flag rises for this long
