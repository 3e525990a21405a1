# Sweep behind docs/guide.md, "Choosing mu, rho and h": the triple integrator with
# measurement noise of amplitude 1e-4 on every state; mu x h = 3 x 3 = 9 cases.
# The residual (max |x| over the last 20 % of the horizon) shows how far the noise
# keeps the loop from 0:  homdisc batch configs/sweeps/guide_h_noise.yaml -o out/guide_h
name: guide-h-noise
A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
B: [[0], [0], [1]]
mu: {sweep: [-0.5, -0.25, 0.2]}
rho: 1.0
h: {sweep: [0.01, 0.05, 0.2]}
simulation:
  x0: [1, 0, 0]
  t_final: 30.0
  schemes: [explicit, consistent]
noise:
  measurement: {kind: uniform, amplitude: 1.0e-4, seed: 2}
certify:
  delta_points: 40
  sphere_points: 400
  k_max: 12
