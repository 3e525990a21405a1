# Paper, Remark 3: double integrator, mu = -1, rho = 2 (G_d = diag(2, 1)).
# X, Y from the Remark's closed form with x11 = 1:
#   X = [[1, -rho(1-mu)], [-rho(1-mu), 7 (2-mu)^2 rho^2 (1-mu) / 8]]   = [[1, -4], [-4, 63]]
#   Y = rho^2 (2-mu)(1-mu) [ (8 - 7(2-mu))/8, -7 rho (2-mu)/8 ]
#     = 24 [-13/8, -42/8]                                             = [[-39, -126]]
# (they satisfy the LMI exactly). Paper: r* = 1 and lambda_min(Delta(delta)) > 0
# on (0, 1]. h = 0.05 is our choice for the simulation (hhat = 1/(|mu| rho n) = 0.25).
name: paper-remark-n2
A: [[0, 1], [0, 0]]
B: [[0], [1]]
mu: -1.0
rho: 2.0
h: 0.05
design:
  X: [[1.0, -4.0], [-4.0, 63.0]]
  Y: [[-39.0, -126.0]]
simulation:
  x0: [1, 0]
  t_final: 5.0
