# Not in the paper: a 4-integrator chain, finite-time (mu = -0.5, rho = 1).
# No X, Y given: the LMI (equation (10), Theorem 3) is solved as an SDP
# (the defaults: objective "max_margin", normalization X[0][0] = 1).
name: sdp-chain4-ft
A: [[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 0, 0]]
B: [0, 0, 0, 1]            # a flat list is a single column
mu: -0.5
rho: 1.0
h: 0.05
simulation:
  x0: [1, 0, 0, 0]
  t_final: 10.0
