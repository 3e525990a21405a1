# Beyond the paper: a three-input cascade (Assumption 2) with nearly fixed-time control
# (all mu_i > 0, so Corollary 4 of the paper applies) and LMI designs by the SDP.
#   block 1 (states 1-2): double integrator, mu1 = 0.25, rho1 = 1
#   block 2 (states 3-4): double integrator, mu2 = 0.4,  rho2 = 1.5  (mu_i <= 1/n_i = 0.5)
#   block 3 (state 5):    single integrator, mu3 = 0.5,  rho3 = 2    (mu_i <= 1/n_i = 1)
# Couplings (the * blocks of equation (4)): x3 -> x1' (A[0][2] = 1), x5 -> x2'
# (A[1][4] = 0.5), x5 -> x4' (A[3][4] = 1).
# From the large x0 below with h = 0.2, the explicit scheme blows up, the consistent and
# full schemes converge toward 0 (nearly fixed-time: polynomially, not in finite time).
name: multi-three-block-fxt
A:
  - [0, 1, 1, 0, 0]
  - [0, 0, 0, 0, 0.5]
  - [0, 0, 0, 1, 0]
  - [0, 0, 0, 0, 1]
  - [0, 0, 0, 0, 0]
B:
  - [0, 0, 0]
  - [1, 0, 0]
  - [0, 0, 0]
  - [0, 1, 0]
  - [0, 0, 1]
blocks: [2, 2, 1]
mu: [0.25, 0.4, 0.5]
rho: [1.0, 1.5, 2.0]
h: 0.2
simulation:
  x0: [1000, -1000, 500, 0, 200]
  t_final: 10.0
certify:
  delta_points: 100
  sphere_points: 1000
