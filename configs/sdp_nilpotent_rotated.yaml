# Not in the paper: a nilpotent, controllable single-input plant that is NOT in
# chain form, to exercise the general G0 solve (equation (8) of the paper).
# Made as A = T J T^{-1}, B = T e3, with J the 3-integrator chain
# (J = [[0,1,0],[0,0,1],[0,0,0]]) and the unimodular integer matrix
#   T = L U = [[1,0,0],[1,1,0],[0,-1,1]] @ [[1,0,1],[0,1,1],[0,0,1]]
#     = [[1,0,1],[1,1,2],[0,-1,0]],   T^{-1} = [[2,-1,-1],[0,0,-1],[-1,1,1]].
# Hence A^3 = 0 exactly and rank[B, AB, A^2 B] = 3. SDP design (no X, Y).
name: sdp-nilpotent-rotated
A: [[0, 0, -1], [-1, 1, 0], [1, -1, -1]]
B: [[1], [2], [0]]
mu: -0.3
rho: 1.5
h: 0.05
design:
  objective: feasibility
  normalization: x11
simulation:
  x0: [1, 1, 0]
  t_final: 10.0
