# A DC motor driving a load through a flexible shaft - a plant written as a user would write it.
# States: armature current, motor speed, load speed, shaft twist and the shaft torque, which is an
# algebraic state (tau = k phi + c (w_m - w_l)). Every state is measured. The electrical pole sits
# near -4000 rad/s: at 1 kHz it is 4x the sample rate in rad/s, and at 500 Hz 8x. Faults on the
# voltage (a failing driver) and on the load torque (a jam). The shaft stiffness drifts with
# temperature between 40 and 60 N m/rad: the scheduling parameter.
format: apo_ros/model/1
name: motor_flex
description: DC motor, flexible shaft, load; shaft torque algebraic; all states measured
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
  outputs: [i_meas, w_m_meas, w_l_meas, phi_meas, tau_meas]
  units: {i: A, w_m: rad/s, w_l: rad/s, phi: rad, tau: N m, V: V, T_l: N m, i_meas: A, w_m_meas: rad/s,
          w_l_meas: rad/s, phi_meas: rad, tau_meas: N m}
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
    [0, 0, 0, 1, 0],
    [0, 0, 0, 0, 1]]
