# A plant that is not an integrator chain: DC-motor position loop (nearly fixed time, mu > 0).
# States: angle, speed, current; input: voltage. A is not nilpotent (friction 0.1,
# back-EMF 0.5, winding resistance 8), so the design computes K0 with A + B K0 nilpotent
# and the continuous loop x' = Ax + B(K0x + K(x)) is homogeneous.
# The sampled schemes act on the REAL plant (A_h, B_h of this A). The certificate then
# holds at this h only, on certify.radius_range (default 1e-6..1e6 times ‖x0‖_d):
# for mu > 0 there is no deadbeat ball: ‖x‖_d decreases over k* samples on the grid of
# the range (nothing is claimed below it; the worst ratio is at the bottom of the range:
# for mu > 0 small states are slow). Expected: certify exit 0 (k* = 1). Simulation: nearly
# fixed-time, i.e. fast from large states and slow near 0 (all schemes at ‖x‖ ≈ 0.14 at t = 6).
name: dc-motor-fxt
A: [[0, 1, 0], [0, -0.1, 2], [0, -0.5, -8]]
B: [[0], [0], [4]]
mu: 0.2
rho: 1.0
h: 0.02
simulation:
  x0: [1, 0, 0]
  t_final: 6.0
certify:
  delta_points: 40      # number of radii ‖x‖_d of the grid (modest: batch runs this file)
  sphere_points: 300
  k_max: 4
