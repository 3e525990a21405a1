"""The radii of Lemma 2 that define r* (r̲⁻ for μ < 0, the bound r̄⁺ for μ > 0). No I/O.

Both functions of r are monotone (‖d(s)‖ ≤ 1 for s ≤ 0 in the P-norm), so a bracket
plus bisection on ln r is exact up to :data:`RADIUS_TOL`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import HomdiscError

__all__ = ["lower_minus_radius", "upper_plus_radius", "RADIUS_TOL",
           "UPPER_PLUS_ENLARGE"]

#: r̄⁺ is enlarged by this factor so that it strictly exceeds the max (Lemma 2, item 3)
UPPER_PLUS_ENLARGE = 1e-6
#: relative tolerance of the bisection on ln r
RADIUS_TOL = 1e-12


def _bisect_log(fun, lo: float, hi: float, tol: float = RADIUS_TOL) -> tuple[float, float]:
    """fun(lo) is True, fun(hi) is False (or vice versa, consistently): shrink the bracket
    [lo, hi] in ln r until its width is below tol·(1 + |lo|). Returns (lo, hi)."""
    f_lo = fun(lo)
    for _ in range(400):
        if abs(hi - lo) <= tol * (1.0 + abs(lo)):
            break
        mid = 0.5 * (lo + hi)
        if fun(mid) == f_lo:
            lo = mid
        else:
            hi = mid
    return lo, hi


def lower_minus_radius(F: np.ndarray, dil, rho0: float = 1.0) -> float:
    """r̲⁻ at a base step with local radius rho0 = (ĥ/h₀)^{1/μ} (1 at h₀ = ĥ):
    sup{r ∈ (0, rho0] : max_{i=1..n−1} ‖d(−ln rho0) F^i d(ln r)‖ ≤ 1} (μ < 0).

    The i = 0 term ‖d(ln(r/rho0))‖ ≤ 1 holds for every r ≤ rho0. Returned in the same
    units as rho0 (divide by rho0 for the ĥ convention).

    Parameters
    ----------
    F : ndarray
        F_{h₀} (n, n).
    dil : Dilation
        The design's dilation.
    rho0 : float
        (ĥ/h₀)^{1/μ}.

    Returns
    -------
    float

    Raises
    ------
    HomdiscError
        When no r > 0 satisfies the inequality.
    """
    n = F.shape[0]
    powers = [np.linalg.matrix_power(F, i) for i in range(1, n)]
    if not powers:
        return rho0
    Dm = dil.d(-math.log(rho0))
    Fs = np.stack([Dm @ Fi for Fi in powers])

    def phi_ok(lnr: float) -> bool:
        M = np.einsum("kij,jl->kil", Fs, dil.d(lnr))
        return bool(np.max(dil.opnorm(M)) <= 1.0)

    top = math.log(rho0)
    if phi_ok(top):
        return rho0
    lo = top - 1.0
    while not phi_ok(lo):
        lo = top - 2.0 * (top - lo)
        if lo < top - 1e4:
            raise HomdiscError("certify: no r > 0 with max‖F^{i-1} d(ln r)‖ ≤ 1 found")
    lo, _hi = _bisect_log(phi_ok, lo, top)
    return math.exp(lo)  # the side where the inequality holds


def upper_plus_radius(F: np.ndarray, L: np.ndarray, dil, rho0: float = 1.0) -> float:
    """r̄⁺ at a base step with rho0 = (ĥ/h₀)^{1/μ} (μ > 0): (1 + 1e-6) times the smallest r
    with Σ_{i=1..n} ‖d(−ln r) F^{i−1} L d(ln rho0)‖ ≤ 1 — a bound.

    Parameters
    ----------
    F : ndarray
        F_{h₀} (n, n).
    L : ndarray
        L_{h₀} (n, n).
    dil : Dilation
        The design's dilation.
    rho0 : float
        (ĥ/h₀)^{1/μ}.

    Returns
    -------
    float

    Raises
    ------
    HomdiscError
        When no finite r satisfies the inequality.
    """
    n = F.shape[0]
    Dp = dil.d(math.log(rho0))
    terms = np.stack([np.linalg.matrix_power(F, i) @ L @ Dp for i in range(n)])

    def psi_ok(lnr: float) -> bool:
        M = np.einsum("ij,kjl->kil", dil.d(-lnr), terms)
        return bool(np.sum(dil.opnorm(M)) <= 1.0)

    hi = math.log(rho0)
    step = 1.0
    while not psi_ok(hi):
        hi += step
        step *= 2.0
        if step > 1e5:
            raise HomdiscError("certify: no finite r with Σ‖d(−ln r)F^{i−1}L‖ ≤ 1 found")
    lo = hi - 1.0
    step = 1.0
    while psi_ok(lo):
        lo -= step
        step *= 2.0
        if step > 1e5:  # ψ ≤ 1 for every r: the bound is 0 (cannot happen for L ≠ 0)
            return 0.0
    _lo, hi = _bisect_log(psi_ok, lo, hi)
    return math.exp(hi) * (1.0 + UPPER_PLUS_ENLARGE)


# ----------------------------------------------------------------------------- grids
