# Paper, multi-input example (section "Multi-input system", Fig. 4):
# the n = 3 finite-time chain (block 1) in cascade with the Remark's double integrator
# (block 2), coupled through A12 = [[1, 0], [0, 0], [0, 0]] (x2 drives the first state of
# block 1).
#   block 1: mu1 = -0.25, rho1 = 1, the paper's printed X, Y (as in paper_si_ft.yaml)
#   block 2: mu2 = -1, rho2 = 2 (the caption's rho2 = -1 is a misprint; see
#            docs/theory.md, section 13),
#            X, Y = the Remark's closed form with x11 = 1 (design.remark_XY(-1, 2)):
#            X = [[1, -4], [-4, 63]], Y = [[-39, -126]] (exact solution of the LMI)
# x1(0) = [1, -1, 0], x2(0) = [1, 0], h = 0.05.
# Paper: x1 = 0 for t >= 7.35 and x2 = 0 for t >= 4.2; these times are not reproducible
# from the stated data (docs/theory.md, section 13). What holds: both blocks reach 0 in
# finite time under the consistent and the full schemes, block 2 first; the explicit scheme chatters.
name: paper-cascade
A:
  - [0, 1, 0, 1, 0]
  - [0, 0, 1, 0, 0]
  - [0, 0, 0, 0, 0]
  - [0, 0, 0, 0, 1]
  - [0, 0, 0, 0, 0]
B:
  - [0, 0]
  - [0, 0]
  - [1, 0]
  - [0, 0]
  - [0, 1]
blocks: [3, 2]
mu: [-0.25, -1.0]
rho: [1.0, 2.0]
h: 0.05
design:
  blocks_override:
    - X: [[1.0, -1.5, 0.6063], [-1.5, 3.5187, -4.3984], [0.6063, -4.3984, 49.3488]]
      Y: [[2.8828, -39.4523, -49.3488]]
    - X: [[1.0, -4.0], [-4.0, 63.0]]
      Y: [[-39.0, -126.0]]
simulation:
  x0: [1, -1, 0, 1, 0]
  t_final: 10.0
