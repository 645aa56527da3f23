"""apo_ros: Adaptive Polytopic Observer for actuator-fault estimation in LPV descriptor systems.

The math core (model, checks, decoupling, design, pipo, observer, evaluator, plant, scenario,
metrics) imports no ROS; the rclpy adapters live in ``apo_ros.ros``.
"""
import os as _os

# The matrices here are tiny (n + m ~ 10): a BLAS thread pool only adds threads that spin after
# every call (measured: a second thread burning as much CPU as the node itself). One thread,
# unless the user chose otherwise; this must run before numpy is first imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
