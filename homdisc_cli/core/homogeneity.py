"""What homogeneity says about time and sampling period (numeric core, no I/O).

Two scalar relations of the paper that the reports and plots need, implemented once:

- **Time.** On the continuous closed loop of Theorem 3 the canonical homogeneous norm
  obeys d/dt ‖x‖_d = −ρ‖x‖_d^{1+μ}, hence ‖x(t)‖_d^{−μ} = ‖x0‖_d^{−μ} + μρt.
  :func:`time_to_level` is the time to go from ‖x‖_d = r0 to ‖x‖_d = r (r ≤ r0):
  (r^{−μ} − r0^{−μ})/(μρ). For μ < 0 and r = 0 it is the settling time
  T(x0) = ‖x0‖_d^{−μ}/(−μρ) (:func:`settling_time`); for μ > 0 it is below 1/(ρμr^μ)
  whatever r0 (:func:`fixed_time_bound`: the time to enter ‖x‖_d ≤ r from anywhere).
- **Sampling period.** The dilation moves a state along its homogeneous norm and
  rescales the sampling period at the same time (Lemma 1 of the paper,
  "homogeneity of discretization":
  z_h(d(s)x) = d(s) z_{e^{μs}h}(x)). A state with ‖x‖_d = r sampled with period h
  therefore behaves exactly like a state on the unit sphere ‖v‖_d = 1 sampled with
  period h·r^μ. The certificate is computed on the unit sphere for the steps δĥ, so
  the grid point δ stands, at the spec's h, for the states with
  δ·ĥ = h·r^μ, i.e. ‖x‖_d = r = (δĥ/h)^{1/μ} (:func:`hnorm_of_delta`,
  :func:`delta_of_hnorm`). Since this holds for every h > 0, a certificate on
  δ ∈ (0, r*] says the same about every sampling period: only which states a grid
  point represents changes with h.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DesignError
from . import constants as _C
from .text import num

__all__ = [
    "time_to_level",
    "settling_time",
    "fixed_time_bound",
    "hnorm_of_delta",
    "delta_of_hnorm",
    "continuous_reference",
    "mu_violation",
    "rho_violation",
]


def mu_violation(mu: float, n_tilde: int, label: str = "ñ") -> str | None:
    """Why μ is not an admissible homogeneity degree for a plant of index ñ, or None.

    Admissible: μ ∈ [−1, 1/ñ] (Theorem 3), μ ≠ 0 and |μ| ≥ ``MU_MIN`` (below it the time
    scale 1/(|μ|ρn) is not a floating-point number). The upper bound allows a relative
    rounding of a few ulps, so a μ computed as 1/ñ in floating point is accepted; −1 is
    exact. The one check of μ: the spec loader and
    :func:`homdisc_cli.synthesis.design.design_controller` both call it.

    Parameters
    ----------
    mu : float
        Homogeneity degree.
    n_tilde : int
        Controllability index ñ of the plant (or n_i of a block).
    label : str, optional
        How messages name ñ (``n_2`` for a block).

    Returns
    -------
    str or None
        The reason, phrased to follow a field name (``mu: <reason>``).
    """
    mu = float(mu)
    if mu == 0:
        return "must be nonzero (mu = 0 is linear feedback; the schemes need mu != 0)"
    if not math.isfinite(mu):
        return f"must be finite, got {mu!r}"
    if abs(mu) < _C.MU_MIN:
        return (f"|mu| = {abs(mu):.3g} is below {_C.MU_MIN:g}: the time scale 1/(|mu| rho n) "
                "of the homogeneous controller is not a floating-point number; for (nearly) "
                "linear feedback use |mu| >= 1e-12 or so")
    hi = 1.0 / n_tilde
    slack = 4 * np.finfo(float).eps
    if not -1.0 <= mu <= hi * (1 + slack):
        return f"must lie in [-1, 1/{label}] = [-1, {num(hi)}] ({label} = {n_tilde}), got {mu!r}"
    return None


def rho_violation(rho: float) -> str | None:
    """Why ρ is not an admissible convergence rate, or None: ρ > 0 and within ``RHO_RANGE``
    (far beyond any time scale; outside it the matrices of the design and of the flow leave
    double precision). The one check of ρ (spec loader, design, these relations).

    Parameters
    ----------
    rho : float
        Convergence rate.

    Returns
    -------
    str or None
        The reason, phrased to follow a field name (``rho: <reason>``).
    """
    rho = float(rho)
    if not rho > 0:
        return f"must be > 0, got {num(rho)}"
    lo, hi = _C.RHO_RANGE
    if not lo <= rho <= hi:
        return (f"{num(rho)} is outside [{lo:g}, {hi:g}]: the design and the flow of such a "
                "rate leave double precision; rescale time instead")
    return None


def _check(mu: float, rho: float) -> tuple[float, float]:
    mu, rho = float(mu), float(rho)
    if mu == 0 or not np.isfinite(mu):
        raise DesignError(f"mu: must be finite and nonzero, got {mu}")
    reason = rho_violation(rho)
    if reason:
        raise DesignError(f"rho: {reason}")
    return mu, rho


def time_to_level(r0, r, mu: float, rho: float):
    """Time for the continuous closed loop to go from ‖x‖_d = ``r0`` to ‖x‖_d = ``r``.

    (r^{−μ} − r0^{−μ})/(μρ) when r < r0, 0 when r ≥ r0; for μ < 0, r = 0 gives the
    settling time. For μ > 0, r = 0 is never reached: +inf. Works on arrays
    (broadcast); r0 = +inf is allowed for μ > 0 (the fixed-time bound).

    Parameters
    ----------
    r0 : float or ndarray
        Starting ‖x(0)‖_d ≥ 0 (+inf allowed for μ > 0).
    r : float or ndarray
        Target level ‖x‖_d ≥ 0.
    mu : float
        Homogeneity degree μ ≠ 0.
    rho : float
        Convergence rate ρ > 0.
    """
    mu, rho = _check(mu, rho)
    r0 = np.asarray(r0, dtype=float)
    r = np.asarray(r, dtype=float)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        a = np.where(r > 0, np.power(np.where(r > 0, r, 1.0), -mu), np.inf if mu > 0 else 0.0)
        b = np.where(r0 > 0, np.power(np.where(r0 > 0, r0, 1.0), -mu),
                     np.inf if mu > 0 else 0.0)
        b = np.where(np.isinf(r0), 0.0 if mu > 0 else np.inf, b)
        t = (a - b) / (mu * rho)
    out = np.where(r >= r0, 0.0, t)
    return float(out) if out.ndim == 0 else out


def settling_time(r0, mu: float, rho: float):
    """T(x0) = ‖x0‖_d^{−μ}/(−μρ) for μ < 0 (consequence of Theorem 3); +inf for μ > 0
    (a fixed-time loop reaches 0 only asymptotically) unless r0 = 0.

    Parameters
    ----------
    r0 : float or ndarray
        Starting ‖x(0)‖_d ≥ 0.
    mu : float
        Homogeneity degree μ ≠ 0.
    rho : float
        Convergence rate ρ > 0.
    """
    return time_to_level(r0, 0.0, mu, rho)


def fixed_time_bound(mu: float, rho: float, r: float = 1.0) -> float:
    """For μ > 0: every trajectory of the continuous loop, from any x0, has entered
    ‖x‖_d ≤ r by the time 1/(ρμr^μ). For μ < 0 there is no uniform bound: +inf.

    Parameters
    ----------
    mu : float
        Homogeneity degree μ ≠ 0.
    rho : float
        Convergence rate ρ > 0.
    r : float, optional
        Level ‖x‖_d to reach (default 1: the unit ball).
    """
    mu, rho = _check(mu, rho)
    if mu < 0:
        return float("inf")
    return float(time_to_level(np.inf, r, mu, rho))


def hnorm_of_delta(delta, mu: float, hhat: float, h: float):
    """‖x‖_d = (δĥ/h)^{1/μ}: the norm of the states that the certificate's grid point δ
    (step δĥ on the unit sphere) stands for at the sampling period ``h``.

    Parameters
    ----------
    delta : float or ndarray
        Normalized steps δ > 0 of the certificate's grid.
    mu : float
        Homogeneity degree μ ≠ 0.
    hhat : float
        The reference sampling period ĥ = 1/(|μ|ρn).
    h : float
        The sampling period.
    """
    mu = float(mu)
    with np.errstate(over="ignore", divide="ignore"):
        out = np.power(np.asarray(delta, dtype=float) * float(hhat) / float(h), 1.0 / mu)
    return float(out) if np.ndim(out) == 0 else out


def delta_of_hnorm(r, mu: float, hhat: float, h: float):
    """δ = h·r^μ/ĥ: the inverse of :func:`hnorm_of_delta`.

    Parameters
    ----------
    r : float or ndarray
        Homogeneous norms ‖x‖_d > 0.
    mu : float
        Homogeneity degree μ ≠ 0.
    hhat : float
        The reference sampling period ĥ = 1/(|μ|ρn).
    h : float
        The sampling period.
    """
    mu = float(mu)
    with np.errstate(over="ignore", divide="ignore"):
        out = float(h) * np.power(np.asarray(r, dtype=float), mu) / float(hhat)
    return float(out) if np.ndim(out) == 0 else out


def continuous_reference(mu: float, n: int, k: int, deltas) -> np.ndarray:
    """‖x(t)‖_d at t = kδĥ for the continuous closed loop from ‖x(0)‖_d = 1:
    ‖x(t)‖_d^{−μ} = 1 + μρt and μρkδĥ = sign(μ)·kδ/n (0 once reached for μ < 0).

    Parameters
    ----------
    mu : float
        Homogeneity degree μ ≠ 0.
    n : int
        State dimension.
    k : int or ndarray
        Number of steps.
    deltas : ndarray
        Normalized steps δ.
    """
    deltas = np.asarray(deltas, dtype=float)
    base = 1.0 + np.sign(mu) * k * deltas / n
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(base > 0, np.power(np.maximum(base, _C.SCALE_FLOOR), -1.0 / mu), 0.0)
    return out
