# Sweep behind docs/guide.md, "Choosing mu, rho and h" (not run by `homdisc batch
# configs/`): the triple integrator x''' = u, SDP design, mu x rho = 4 x 3 = 12 cases,
# no noise. Read settling times and input peaks of the consistent scheme off
# summary.csv:  homdisc batch configs/sweeps/guide_mu_rho.yaml -o out/guide_mu_rho
name: guide-mu-rho
A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
B: [[0], [0], [1]]
mu: {sweep: [-0.75, -0.5, -0.25, 0.2]}
rho: {sweep: [0.5, 1.0, 2.0]}
h: 0.02
simulation:
  x0: [1, 0, 0]
  t_final: 30.0
  schemes: [explicit, consistent, continuous]
certify:
  delta_points: 40
  sphere_points: 400
  k_max: 12
