# Single-track (bicycle) vehicle model, scheduled by theta = 1/v_x - a plant written as a user
# would write it, with the tyre forces in kN (vehicle.yaml has them in N: the same
# plant, and every check gives the same verdict).
# States: sideslip beta [rad], yaw rate r [rad/s]; algebraic: front and rear tyre forces [kN].
# Outputs: yaw rate (gyro), lateral acceleration at the CG and at the front axle.
# Inputs: steering angle delta [rad], yaw moment from differential braking Mz [N m].
format: apo_ros/model/1
name: vehicle_kn
constants:
  mass: 1500.0
  Iz: 2500.0
  lf: 1.2
  lr: 1.6
  Cf: 80000.0   # cornering stiffness N/rad
  Cr: 100000.0
parameters:
  - {name: inv_vx, min: 0.025, max: 0.1}   # 1/v_x for v_x in [10, 40] m/s
labels:
  states: [beta, r, Fyf, Fyr]
  inputs: [delta, Mz]
  outputs: [r_gyro, ay, ay_front]
  faults: [delta]
  units: {beta: rad, r: rad/s, Fyf: kN, Fyr: kN, delta: rad, Mz: N m, r_gyro: rad/s, ay: m/s^2,
          ay_front: m/s^2}
nominal: {delta: 0.05, Mz: 500.0}   # typical amplitudes: 3 degrees of steering, a braking yaw moment
E: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0]]
A:
  constant: [[0.0, -1.0, 0.0, 0.0],
             [0.0, 0.0, "1000*lf/Iz", "-1000*lr/Iz"],
             ["-Cf/1000", 0.0, -1.0, 0.0],
             ["-Cr/1000", 0.0, 0.0, -1.0]]
  inv_vx: [[0.0, 0.0, "1000/mass", "1000/mass"],
           [0.0, 0.0, 0.0, 0.0],
           [0.0, "-Cf*lf/1000", 0.0, 0.0],
           [0.0, "Cr*lr/1000", 0.0, 0.0]]
B: [[0.0, 0.0], [0.0, "1/Iz"], ["Cf/1000", 0.0], [0.0, 0.0]]
C: [[0.0, 1.0, 0.0, 0.0],
    [0.0, 0.0, "1000/mass", "1000/mass"],
    [0.0, 0.0, "1000/mass + 1000*lf*lf/Iz", "1000/mass - 1000*lf*lr/Iz"]]
