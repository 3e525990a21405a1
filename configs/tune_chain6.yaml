# Not in the paper: a 6-integrator chain, finite-time (mu = -0.2, rho = 1).
# The default SDP design does not pass `homdisc certify` (no k* <= 10 on the default
# grid of 200 delta x 2000 sphere points). `homdisc tune configs/tune_chain6.yaml -o out`
# searches the designs that solve the linear matrix inequality (10) (and mu in the range below, nearest to
# -0.2 first) for one whose consistent discretization is certified; out/tuned.yaml then
# passes `homdisc certify out/tuned.yaml` (exit 0).
name: tune-chain6
A:
  - [0, 1, 0, 0, 0, 0]
  - [0, 0, 1, 0, 0, 0]
  - [0, 0, 0, 1, 0, 0]
  - [0, 0, 0, 0, 1, 0]
  - [0, 0, 0, 0, 0, 1]
  - [0, 0, 0, 0, 0, 0]
B: [0, 0, 0, 0, 0, 1]
mu: -0.2
rho: 1.0
h: 0.05
simulation:
  x0: [1, 0, 0, 0, 0, 0]
  t_final: 20.0
tune:
  mu: [-0.2, -0.02]
  budget: 300
  seed: 0
