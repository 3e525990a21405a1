# Paper, finite-time example (mu < 0): triple integrator x''' = u.
# n = 3 chain, mu = -0.25, rho = 1, sampled with h = 0.05 from x0 = [1, -1, 0].
# X, Y are the values printed in the paper (rounded to 4 decimals, so the LMI
# residual is ~1e-4, not 0); they give G_d = diag(1.5, 1.25, 1).
# Paper: the consistent scheme reaches x = 0, u = 0 for t >= 4.65; the explicit
# scheme chatters and does not converge.
name: paper-si-ft
A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
B: [[0], [0], [1]]
mu: -0.25
rho: 1.0
h: 0.05
design:
  X: [[1.0, -1.5, 0.6063], [-1.5, 3.5187, -4.3984], [0.6063, -4.3984, 49.3488]]
  Y: [[2.8828, -39.4523, -49.3488]]
simulation:
  x0: [1, -1, 0]
  t_final: 8.0
