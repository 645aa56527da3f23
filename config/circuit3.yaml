# A variant of the circuit of Section 4 (eq. 54) with three actuators of which two are monitored:
# a third voltage source e3 sits in the branch the two algebraic loops share (+ in loop 3, - in loop 4). labels.faults names the fault channels.
# States are the four currents, inputs the two voltage sources, theta the deviations of the
# variable resistors R1 and R6. The vertices A_i, R_i are computed from these affine terms
# (never typed by hand): the paper's printed R_i are in reverse vertex order (NOTES erratum 1).
format: apo_ros/model/1
name: circuit3
description: the Section 4 network with a third source e3 shared by the two algebraic loops; faults on e1 and e3 only (n=4 m=3 p=3 p_f=2 q=1 l=2)
constants:
  R11: 15.0   # R1 + R3 + R5 [ohm]
  R22: 40.0   # R4 + R6 + R7
  R33: 25.0   # R2 + R3 + R4
  R44: 20.0   # R5 + R7 + R8
  R3: 3.0
  R4: 5.0
  R5: 2.0
  R7: 8.0
  L1: 0.3     # [H]
  L2: 0.65
parameters:   # in the paper's rho ordering: theta1 is the most significant vertex bit
  - {name: theta1, min: -0.5, max: 0.5}
  - {name: theta2, min: -1.0, max: 1.0}
labels:
  states: [i1, i2, i3, i4]
  inputs: [e1, e2, e3]
  faults: [e1, e3]     # e2 is not monitored: its faults are not estimated (A4: p_f + q <= m)
  outputs: [y1, y2, y3]
  disturbances: [d]
E: [[1.0, 0.0, 0.0, 0.0],
    [0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0]]
A:
  constant: [["-R11/L1", 0.0,        "R3/L1", "R5/L1"],
             [0.0,       "-R22/L2",  "R4/L2", "R7/L2"],
             ["R3",      "R4",       "-R33",  0.0],
             ["R5",      "R7",       0.0,     "-R44"]]
  theta1: [["-1/L1", 0.0, 0.0, 0.0],
           [0.0,     0.0, 0.0, 0.0],
           [0.0,     0.0, 0.0, 0.0],
           [0.0,     0.0, 0.0, 0.0]]
  theta2: [[0.0, 0.0,     0.0, 0.0],
           [0.0, "-1/L2", 0.0, 0.0],
           [0.0, 0.0,     0.0, 0.0],
           [0.0, 0.0,     0.0, 0.0]]
B: [[0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0],
    [1.0, 0.0, 1.0],
    [0.0, 1.0, -1.0]]
# F omitted: F = the columns of B of the fault channels (e1, e3).
R:
  constant: [[0.0], [0.0], [0.7], [0.2]]
  theta1:   [[0.0], [0.0], [1.0], [0.0]]
  theta2:   [[0.0], [0.0], [0.0], [1.0]]
C: [[1.0, 0.0, 0.0, 1.0],
    [0.0, 1.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0]]
H: [[2.0], [1.0], [1.0]]
