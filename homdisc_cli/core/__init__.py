"""The numeric core (no I/O): the dilation and the homogeneous norm, the continuous
control, the closed-loop flow and its quadrature, the sampled-data matrices (ZOH, W_h),
the block form of multi-input plants, constants and message formatting.
Imports only ``errors`` and ``registry``.
"""
