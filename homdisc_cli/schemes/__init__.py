"""The sampled-time schemes (explicit, full, consistent, semi-implicit, continuous) for
single-input plants and per block for multi-input plants, and the scheme contract. No I/O.
"""
