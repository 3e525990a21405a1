# A plant that is not an integrator chain: DC-motor position loop (finite time, mu < 0).
# States: angle, speed, current; input: voltage. A is not nilpotent (friction 0.1,
# back-EMF 0.5, winding resistance 8), so the design computes K0 with A + B K0 nilpotent
# and the continuous loop x' = Ax + B(K0x + K(x)) is homogeneous.
# The sampled schemes act on the REAL plant (A_h, B_h of this A). The certificate then
# holds at this h only, on certify.radius_range (default 1e-6..1e6 times ‖x0‖_d):
# near 0 the consistent scheme is the exact deadbeat of the sampled plant (proof), outside
# ‖x‖_d decreases over k* samples on the grid. Expected: certify exit 0 (k* = 2), the
# consistent scheme settles to exactly 0, the explicit one chatters.
name: dc-motor-ft
A: [[0, 1, 0], [0, -0.1, 2], [0, -0.5, -8]]
B: [[0], [0], [4]]
mu: -0.5
rho: 1.0
h: 0.02
simulation:
  x0: [1, 0, 0]
  t_final: 6.0
certify:
  delta_points: 40      # number of radii ‖x‖_d of the grid (modest: batch runs this file)
  sphere_points: 300
  k_max: 4
