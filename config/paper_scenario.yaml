# The paper's scenario (Section 4) as a scenario file; the built-in default of `simulate` and the
# plant node is the same (a test keeps them equal). Copy this file to write your own.
format: apo_ros/scenario/1
name: paper
duration: 40.0        # [s]
rate: 1000.0          # [Hz] sample rate; u, f, d and theta are held between samples
seed: 1               # seeds d and the sensor noise
inputs:               # one list of terms per input (model labels), summed
  e1: [{sine: {amplitude: 12.0, omega: 2.5}}]      # u1 = 12 sin(2.5 t)
  e2: [{constant: 5.0}]                             # u2 = 5
faults:               # f_j = gain * u_j on [start, end]  (or {start, end, signal: [terms]})
  e1: [{start: 8.0, end: 15.0, gain: 0.35}]
  e2: [{start: 20.0, end: 30.0, gain: 0.25}]
theta:                # the paper gives no theta(t); these sweep the whole box
  theta1: [{sine: {amplitude: 0.5, omega: 0.7}}]
  theta2: [{sine: {amplitude: 1.0, omega: 0.3, phase: 1.5707963267948966}}]
disturbance: {amplitude: 1.0}   # d uniform on [-1, 1], drawn every sample
noise: {std: 0.0}               # Gaussian sensor noise on y
