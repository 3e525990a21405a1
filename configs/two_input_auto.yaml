# A two-input plant that is not in the block form of Assumption 2 (`blocks: auto`).
# In the coordinates z = T⁻¹x it is a chain of 2 and a chain of 3, one input each; here
# the states are mixed (x1 = z1 + z4, x2 = z2 + z5, x5 = z5 + z1/2 in the construction)
# so A is not block upper triangular for any block sizes. `blocks: auto` lets homdisc find
# T (Luenberger-style, from the controllability chains), design each block in z and run
# certify / simulate in the user's x; gains.json records T. mu and rho are scalars here:
# a per-block list would refer to the detected block order (gains.json: transform.blocks).
name: two-input-auto
A: [[0, 1, 0, 0, 0], [0, 0, 1, 0, 0], [0, 0, 0, 0, 0], [-0.5, 0, 0, 0.5, 1], [0.25, 0.5, 0, -0.25, -0.5]]
B: [[0, 0], [1, 0], [0, 1], [0, 0], [1, 0]]
blocks: auto
mu: -0.3
rho: 1.0
h: 0.05
simulation:
  x0: [1, 0, -1, 0.5, 0]
  t_final: 8.0
certify:
  delta_points: 30
  sphere_points: 200
  k_max: 4
