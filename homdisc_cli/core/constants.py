"""Every numeric guard and tolerance of homdisc, in one place (in the spirit of cvxpy's
``settings.py``): the Python core reads them here, and the C exporter writes the same
values into the generated code. No I/O, no numpy beyond the machine constants.

Overflow guards (IEEE double: exp(x) is finite for x < ln(DBL_MAX) ≈ 709.78):
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "EXP_MAX",
    "EXP_SUM_MAX",
    "DILATION_EXP_MAX",
    "TINY",
    "NEWTON_TOL",
    "NEWTON_MAXITER",
    "NEWTON_ACCEPT",
    "BRACKET_PAD",
    "BALANCE_RATIO",
]

#: exp(x) is evaluated only below this (above: +inf, by definition, without a warning)
EXP_MAX = 709.0
#: a term exp(t) of a sum is added directly only below this: a few such terms still sum
#: below the largest double (above it the sum is rescaled by its largest exponent)
EXP_SUM_MAX = 700.0
#: |s|·max|λ(G_d)| below this: d(s) = V diag(e^{λs}) V⁻¹ stays inside the double range,
#: with room for the state's own scale (up to 1e±300); beyond it the slower scaled paths
DILATION_EXP_MAX = 600.0
#: the smallest positive normal double (a floor for divisions and logarithms)
TINY = float(np.finfo(float).tiny)

#: the one set of constants of the Newton iteration for s = ln‖x‖_d (batched
#: ``Dilation.lognorm_coords``, single-state ``Dilation.lognorm1_z`` and the exported C):
#: stop when a step is below NEWTON_TOL·(1 + |s|) ...
NEWTON_TOL = 4e-16
#: ... or after NEWTON_MAXITER iterations (bisection steps guarantee progress) ...
NEWTON_MAXITER = 80
#: ... or when a Newton step (not a bisection) is below NEWTON_ACCEPT·(1 + |s|): it is the
#: last one, since the error after it is O(step²) (quadratic convergence), below rounding
#: (at 1e-8 the results equal those of a full convergence on the paper designs; 3e-8 not)
NEWTON_ACCEPT = 1e-8
#: the bracket [ln‖x‖/α, ln‖x‖/β] of Theorem 1 is widened by this (relative) for rounding
BRACKET_PAD = 1e-9
#: P with max P_ii / min P_ii above this is evaluated through its unit-diagonal scaling
BALANCE_RATIO = 1e4
