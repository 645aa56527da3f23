"""The ROS-free estimation core: model, assumptions, T1/T2/S, LMI design and tuning, the observer and its run-time rules."""
