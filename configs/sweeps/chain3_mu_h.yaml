# A parameter sweep for `homdisc batch` (not run by `homdisc batch configs/`, which
# does not recurse): triple integrator, SDP design, 3 values of mu × 2 sampling periods
# = 6 cases named chain3-sweep[mu=-0.5,h=0.05], chain3-sweep[mu=-0.5,h=0.1], ...
#   homdisc batch configs/sweeps/chain3_mu_h.yaml -o out/sweep
# Syntax: docs/batch.md.
name: chain3-sweep
A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
B: [[0], [0], [1]]
mu: {sweep: [-0.5, -0.25, 0.2]}
rho: 1.0
h: {sweep: [0.05, 0.1]}
simulation:
  x0: [1, -1, 0]
  t_final: 8.0
  schemes: [explicit, consistent]
certify:
  delta_points: 50
  sphere_points: 500
  k_max: 10
