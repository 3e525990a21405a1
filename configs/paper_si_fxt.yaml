# Paper, nearly fixed-time example (mu > 0): triple integrator x''' = u.
# n = 3 chain, mu = 0.25, rho = 1, h = 0.2, from x0 = [110, -110, 0]
# (the paper prints [110, -110]; n = 3 needs a third entry; see docs/theory.md,
# section 13, item 4).
# X, Y as printed in the paper; G_d = diag(0.5, 0.75, 1) (the paper's stray 1 at
# (2,3) is a misprint; docs/theory.md, section 13, item 3).
# Paper: the explicit scheme blows up; the consistent one stays bounded and
# converges toward 0.
name: paper-si-fxt
A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
B: [[0], [0], [1]]
mu: 0.25
rho: 1.0
h: 0.2
design:
  X: [[1.0, -0.5, -0.8854], [-0.5, 1.5104, -1.1328], [-0.8854, -1.1328, 8.5707]]
  Y: [[2.4609, -6.5883, -8.5707]]
simulation:
  x0: [110, -110, 0]
  t_final: 10.0
