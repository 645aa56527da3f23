"""Every command of apo_ros, in one table: ``python -m apo_ros``/``apo_ros`` dispatch from it,
its ``--help`` lists it, and setup.py installs one executable per entry from it (for
``ros2 run apo_ros <command>``). Plain data: setup.py reads this file without importing apo_ros."""

COMMANDS = {  # name: (module, function, one line of help)
    "design": ("apo_ros.cli.design", "entry", "model file -> checks, LMI design, tuning, verification -> gains file"),
    "simulate": ("apo_ros.cli.simulate", "entry", "plant and observers over a scenario: metrics table and figures"),
    "demo": ("apo_ros.cli.demo", "entry", "plant and observer live as processes, metrics from the topics"),
    "plant": ("apo_ros.ros.plant_node", "main", "the plant-simulator node (u, y, theta, x, f)"),
    "observer": ("apo_ros.ros.observer_node", "main", "the observer node (x_hat, residual, f_hat, /diagnostics)"),
    "record": ("apo_ros.ros.recorder", "main", "topics into a rosbag2 bag folder (MCAP)"),
    "play": ("apo_ros.ros.player", "main", "publish a bag with its original timing"),
    "offline": ("apo_ros.cli.bags", "offline_entry", "the observer over a bag, as fast as possible, into a new bag"),
    "report": ("apo_ros.cli.bags", "report_entry", "figures and metrics from a bag"),
    "recover": ("apo_ros.cli.bags", "recover_entry", "make a cut-short or damaged bag complete again"),
    "view": ("apo_ros.cli.view", "entry", "the topics (live) or a bag on a Foxglove WebSocket server, for Foxglove"),
    "batch": ("apo_ros.cli.fleet", "batch_entry", "every bag of a fleet through the offline pipeline: one table (Parquet, CSV)"),
    "montecarlo": ("apo_ros.cli.fleet", "montecarlo_entry", "randomised runs of a design: ROC, delays, isolation, thresholds for a false-alarm rate"),
}
