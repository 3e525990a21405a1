# Paper, Remark 3 / Fig. 1 caption variant: double integrator,
# mu = -1/2, rho = 2 (the caption says mu = -1/2, the text mu = -1; a misprint, see
# docs/theory.md, section 13, item 2: the closed form satisfies the LMI for every mu).
# G_d = diag(1.5, 1).
# Same closed form as paper_remark_n2.yaml with x11 = 1:
#   rho (1-mu) = 3,  7 (2-mu)^2 rho^2 (1-mu) / 8 = 7 * 6.25 * 4 * 1.5 / 8 = 32.8125
#   rho^2 (2-mu)(1-mu) = 15,  (8 - 7*2.5)/8 = -1.1875,  -7*2*2.5/8 = -4.375
#   X = [[1, -3], [-3, 32.8125]],  Y = 15 [-1.1875, -4.375] = [[-17.8125, -65.625]]
# (exact binary fractions: the LMI residual is 0).
name: paper-remark-n2-mu-half
A: [[0, 1], [0, 0]]
B: [[0], [1]]
mu: -0.5
rho: 2.0
h: 0.05
design:
  X: [[1.0, -3.0], [-3.0, 32.8125]]
  Y: [[-17.8125, -65.625]]
simulation:
  x0: [1, 0]
  t_final: 5.0
