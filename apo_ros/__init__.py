"""apo_ros: Adaptive Polytopic Observer for actuator-fault estimation in LPV descriptor systems.

The math core (model, checks, decoupling, design, pipo, observer, evaluator, plant, scenario,
metrics) imports no ROS; the rclpy adapters live in ``apo_ros.ros``.
"""
__version__ = "0.1.0"
