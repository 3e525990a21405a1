# Not in the paper: triple integrator, nearly fixed-time (mu = 0.2 <= 1/3,
# rho = 1), h = 0.1, SDP design (no X, Y), started far from 0.
name: sdp-chain3-fxt
A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
B: [[0], [0], [1]]
mu: 0.2
rho: 1.0
h: 0.1
simulation:
  x0: [10, -10, 0]
  t_final: 10.0
