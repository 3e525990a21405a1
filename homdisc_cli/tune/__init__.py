"""The search over designs (and μ, ρ) for one whose consistent discretization is certified.
"""
