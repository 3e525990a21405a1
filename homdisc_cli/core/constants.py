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
    "STOPPED_MARGIN",
    "BALANCE_RATIO",
    "LOG_ZERO",
    "LOG_HUGE",
    "SCALE_FLOOR",
    "HUGE",
    "MU_MIN",
    "RHO_RANGE",
    "B_RANGE",
    "DIVERGENCE_BOUND",
    "COND_MAX",
    "COND_MAX_W",
    "PLOT_MAX",
    "SETTLE_TOL",
    "NILPOTENT_TOL",
    "ROUNDOFF_RTOL",
    "REL_SLACK",
    "SYM_RTOL",
    "EIGEN_COND_MAX",
    "WIDE_EXP_LIMIT",
    "WIDE_EXP2_BEYOND",
]

#: exp(x) is evaluated only below this (above: +inf, by definition, without a warning)
EXP_MAX = 709.0
#: a term exp(t) of a sum is added directly only below this: a few such terms still sum
#: below the largest double (above it the sum is rescaled by its largest exponent)
EXP_SUM_MAX = 700.0
#: |s|·max|λ(G_d)| below this: d(s) = V diag(e^{λs}) V⁻¹ stays inside the double range,
#: with room for the state's own scale (up to 1e±300); beyond it the slower scaled paths
DILATION_EXP_MAX = 600.0
#: |E| above which e^E lies outside the double range at both ends (ln of the largest double
#: is 709.8, ln of the smallest subnormal −744.4): the float-arithmetic numbers of the
#: exported single-precision code map such E to 0 or to an infinite double
WIDE_EXP_LIMIT = 800.0
#: a binary exponent k beyond the double range: m·2^k with |m| ≥ 1/2 overflows for k > 1024,
#: and k = 2100 stays beyond it after any scaling by a double's exponent (≥ −1074)
WIDE_EXP2_BEYOND = 2100
#: ln(1 − e^a) = log1p(−e^a) below this a, log(−expm1(a)) above (either one alone loses the
#: relative precision of the result at one end: the standard log1mexp switch at −ln 2)
LOG1MEXP_SWITCH = -0.6931471805599453
#: the smallest positive normal double (a floor for divisions and logarithms)
TINY = float(np.finfo(float).tiny)
#: a positive floor under a norm or a scale used as a divisor (relative residuals, rank
#: thresholds): far below any state homdisc represents, far above the subnormals
SCALE_FLOOR = 1e-300
#: a finite stand-in for +inf where a finite number is needed (an objective's worst value,
#: a count's cap; −HUGE stands for −inf)
HUGE = 1e300
#: log-space limits of a state: max |coordinate| below e^LOG_ZERO is the origin, above
#: e^LOG_HUGE the state has diverged (both inside the double range with room for products)
LOG_ZERO = -650.0
LOG_HUGE = 650.0

#: limits of the spec's numbers (outside them the matrices of the design, the dilation
#: exponents ln δ/μ or ĥ = 1/(|μ|ρn) overflow or underflow double precision):
#: smallest |μ| accepted
MU_MIN = 1e-100
#: accepted convergence rates ρ (far beyond any time scale)
RHO_RANGE = (1e-50, 1e50)
#: magnitudes accepted for the nonzero entries of B
B_RANGE = (1e-100, 1e100)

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
#: a state whose norm bracket lies below the level where the flow stops (μ < 0, δ_eff ≥ 1)
#: by this much (relative) needs no norm iteration: far above the rounding of μs + ln(|μ|ρτ)
STOPPED_MARGIN = 1e-9
#: P with max P_ii / min P_ii above this is evaluated through its unit-diagonal scaling
BALANCE_RATIO = 1e4

#: default of ``simulation.divergence_bound``: ‖x‖₂ above this counts as diverged
DIVERGENCE_BOUND = 1e12
#: a matrix that is inverted (eigenvector matrices, the block and dilation transforms)
#: must have a 2-norm condition number below this
COND_MAX = 1e12
#: the same for W_1 and W_h (their columns scale as h^k/k!, so they are worse conditioned
#: by construction; the exact-rational inverse is used for integrator chains)
COND_MAX_W = 1e14
#: plots draw values up to this magnitude (matplotlib's log-axis margins overflow near the
#: largest double); beyond it a value is not drawn and the panel says so
PLOT_MAX = 1e280
#: default of ``simulation.settle_tol``: a trajectory has settled once ‖x_k‖₂ stays at or
#: below this (the metrics, the plots and the Monte Carlo summary)
SETTLE_TOL = 1e-9
#: default relative tolerance of the nilpotency test of A (‖Aⁿ‖ relative to ‖A‖ⁿ): below it
#: A counts as nilpotent (Assumption 1 reported, the paper's schemes apply as stated)
NILPOTENT_TOL = 1e-6
#: a computed entry below this, relative to the largest one of its kind, is round-off: it
#: is chopped to 0, or (an imaginary part, a coupling) treated as absent
ROUNDOFF_RTOL = 1e-12
#: relative slack of comparisons between computed floats that are equal in exact arithmetic
#: (a horizon that is a multiple of h, a best-so-far test, a structure in a Schur form)
REL_SLACK = 1e-9
#: relative tolerance of the symmetry test of a user-given X (the spec and design_controller)
SYM_RTOL = 1e-8
#: G_d's eigendecomposition d(s) = V e^{Λs} V⁻¹ is used (the fast paths) only when cond(V)
#: is below this; otherwise the scaled matrix-exponential paths
EIGEN_COND_MAX = 1e8
