# An unstable plant: inverted pendulum linearized at the top, theta'' = (g/l) theta + u,
# g/l = 9.81 (eigenvalues ±3.13 1/s), finite time (mu < 0), sampled with h = 0.02.
# A is not nilpotent: K0 = [-9.81, 0] makes A + B K0 the double integrator; the sampled
# schemes act on the real (unstable) sampled plant. Certified at this h on the default
# range 1e-6..1e6 times ‖x0‖_d: the consistent scheme is the exact deadbeat of the
# sampled plant for ‖x‖_d ≤ r1 (proof), and ‖x‖_d decreases every sample above (grid).
# mu = -0.2, rho = 5: with mu = -0.5, rho = 1 the decrease fails above ‖x‖_d ≈ 1e3
# (large states are slow for mu < 0 while the unstable plant is not; certify exit 1 on
# the default range; pass certify.radius_range: [1e-6, 100] for that design).
name: pendulum-ft
A: [[0, 1], [9.81, 0]]
B: [[0], [1]]
mu: -0.2
rho: 5.0
h: 0.02
simulation:
  x0: [0.3, 0]
  t_final: 3.0
certify:
  delta_points: 40      # number of radii ‖x‖_d of the grid (modest: batch runs this file)
  sphere_points: 300
  k_max: 3
