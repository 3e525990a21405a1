"""Sampled-data closed-loop simulation: one trajectory, many at once (Monte Carlo),
perturbations and measurement noise, and the metrics of a trajectory. No I/O.
"""
