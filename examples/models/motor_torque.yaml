# The motor of motor_flex.yaml with a torque sensor but no twist sensor: the twist is known only
# through the algebraic row (tau = k phi + c (w_m - w_l)).
# States: armature current, motor speed, load speed, shaft twist and the shaft torque (algebraic).
# Electrical pole near -4000 rad/s; faults on the voltage and on the load torque; the shaft
# stiffness (40-60 N m/rad) is the scheduling parameter.
format: apo_ros/model/1
name: motor_torque
description: DC motor, flexible shaft, load; the twist not measured, the shaft torque is
constants:
  R: 1.0         # armature resistance [ohm]
  Lm: 0.00025    # armature inductance [H]: R/L = 4000 rad/s
  Kt: 0.05       # torque constant [N m/A]
  Ke: 0.05       # back-emf constant [V s/rad]
  Jm: 0.0001     # motor inertia [kg m^2]
  Jl: 0.0005     # load inertia [kg m^2]
  cs: 0.01       # shaft damping [N m s/rad]
parameters:
  - {name: k_shaft, min: 40.0, max: 60.0}   # shaft stiffness [N m/rad]
labels:
  states: [i, w_m, w_l, phi, tau]
  inputs: [V, T_l]
  outputs: [i_meas, w_m_meas, w_l_meas, tau_meas]
  units: {i: A, w_m: rad/s, w_l: rad/s, phi: rad, tau: N m, V: V, T_l: N m, i_meas: A, w_m_meas: rad/s,
          w_l_meas: rad/s, tau_meas: N m}
nominal: {V: 12.0, T_l: 0.2}   # typical amplitudes: the generic scenario and the calibration use them
E: [[1, 0, 0, 0, 0],
    [0, 1, 0, 0, 0],
    [0, 0, 1, 0, 0],
    [0, 0, 0, 1, 0],
    [0, 0, 0, 0, 0]]
A:
  constant: [["-R/Lm", "-Ke/Lm", 0.0, 0.0, 0.0],
             ["Kt/Jm", 0.0, 0.0, 0.0, "-1/Jm"],
             [0.0, 0.0, 0.0, 0.0, "1/Jl"],
             [0.0, 1.0, -1.0, 0.0, 0.0],
             [0.0, "cs", "-cs", 0.0, -1.0]]
  k_shaft: [[0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 1.0, 0]]
B: [["1/Lm", 0.0],
    [0.0, 0.0],
    [0.0, "-1/Jl"],
    [0.0, 0.0],
    [0.0, 0.0]]
C: [[1, 0, 0, 0, 0],
    [0, 1, 0, 0, 0],
    [0, 0, 1, 0, 0],
    [0, 0, 0, 0, 1]]
