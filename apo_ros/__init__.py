"""apo_ros: the Adaptive Polytopic Observer (APO) for actuator-fault estimation in polytopic
LPV descriptor systems, as a library and as ROS 2 Jazzy nodes.

The library API (everything below imports no ROS; the rclpy nodes live in ``apo_ros.ros``)::

    import apo_ros

    model = apo_ros.load_model("config/circuit.yaml")        # E, A(θ), B, F, R, C, H and the θ box
    report = apo_ros.run_checks(model)                        # pencil, A1-A5, rank(S C F), ...
    design = apo_ros.design_apo(model)                        # Theorem 1 LMI + tuning, verified
    scenario = apo_ros.load_scenario(None, model)             # the paper's scenario for the circuit
    result = apo_ros.simulate(model, scenario, {"APO": (design.gains, None)})
    f_hat = result.runs["APO"].f_hat                          # (N, p_f) fault estimate

    core = apo_ros.ObserverCore(design.gains)                 # the observer, sample by sample
    est = core.run(t_ns, u, y, theta)                         # Estimates(x_hat, r, f_hat)

Files: ``load_gains`` / ``write_gains`` (the ROS 2 parameter file the observer node reads),
``BagReader`` (rosbag2 MCAP bags), ``run_offline`` (the observer over a bag into a new bag),
``make_report`` (figures and metrics from a bag), ``run_batch`` (every bag of a fleet, one
table) and ``run_montecarlo`` (randomised runs: ROC, delays, thresholds; docs/fleet.md). Every bad input raises a subclass of
``ApoError`` naming the file, field or parameter at fault. See docs/ for the formats, the
estimator and its tuning.
"""
import importlib as _importlib
import os as _os

# The matrices here are tiny (n + m ~ 10): a BLAS thread pool only adds threads that spin after
# every call (measured: a second thread burning as much CPU as the node itself). One thread,
# unless the user chose otherwise; this must run before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.2.0"

# name -> module: loaded on first use, so that `import apo_ros` (and every node start) stays
# fast and never imports the LMI solver unless it is asked for
_API = {
    # model and checks
    "PlantModel": "core.model", "load_model": "core.model", "model_from_dict": "core.model",
    "run_checks": "core.checks", "CheckReport": "core.checks", "compute_decoupling": "core.decoupling",
    # design and tuning
    "ApoOptions": "core.design", "design_apo": "core.design", "DesignResult": "core.design",
    "PipoOptions": "core.pipo", "design_pipo": "core.pipo", "TuningReport": "core.tuning",
    # gains and the observer
    "ObserverGains": "core.observer_gains", "GainsFile": "io.gains", "load_gains": "io.gains",
    "write_gains": "io.gains", "model_mismatch": "io.gains",
    "ObserverCore": "core.observer", "Estimates": "core.observer",
    "DetectionSettings": "core.evaluator", "ResidualEvaluator": "core.evaluator", "Detection": "core.evaluator",
    "EstimatorPipeline": "core.pipeline", "PipelineSettings": "core.pipeline",
    # simulation and evaluation
    "Scenario": "sim.scenario", "load_scenario": "sim.scenario", "run_plant": "sim.scenario",
    "PlantRecord": "sim.scenario", "simulate": "sim.simulation", "SimulationResult": "sim.simulation",
    "compute_metrics": "sim.metrics", "RunMetrics": "sim.metrics",
    # bags
    "BagReader": "io.bag", "BagWriter": "io.bag", "run_offline": "jobs.offline", "OfflineResult": "jobs.offline",
    "make_report": "jobs.report",
    # fleets
    "run_batch": "jobs.batch", "BatchResult": "jobs.batch", "run_montecarlo": "jobs.montecarlo",
    "MonteCarloResult": "jobs.montecarlo",
    # errors
    "ApoError": "errors", "ModelError": "errors", "AssumptionError": "errors", "DesignError": "errors",
    "GainsError": "errors", "ScenarioError": "errors", "BagError": "errors", "ParameterError": "errors",
}

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'apo_ros' has no attribute {name!r}")
    value = getattr(_importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return __all__
