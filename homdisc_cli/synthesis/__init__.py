"""The design of the controller (Theorem 3: the linear equations and the linear matrix
inequality (10)), single-input and per block (Assumption 2). No I/O.
"""
