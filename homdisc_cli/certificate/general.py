"""The certificate of a single-input plant whose A is NOT nilpotent, at one sampling period.

The design makes A0 = A + B K0 nilpotent and the continuous closed loop
x' = A0 x + B K(x) homogeneous, so its flow Q_τ is the same closed form as for a chain
(Corollary 1 of the paper). The consistent scheme moves the REAL sampled plant
(A_h, B_h of the actual A): u_k = e_nᵀW_h⁻¹(Q_{nh}(‖x_k‖_d) − A_hⁿ) x_k. The sampled
plant is not homogeneous, so Lemma 1 (one certificate for every h) does not carry over:
the certificate below holds at the given h and on a given range of ‖x‖_d. No I/O.

1. Deadbeat ball (μ < 0; a proof up to rounding). The continuous loop reaches 0 within
   nh exactly when ‖x‖_d^{−μ} ≤ |μ|ρnh, i.e. ‖x‖_d ≤ r0 = (|μ|ρnh)^{1/|μ|}; there
   Q_{nh} = 0, the consistent input is u = −e_nᵀW_h⁻¹A_hⁿ x and the step is x⁺ = F_h x with
   F_h = A_h − B_h e_nᵀW_h⁻¹A_hⁿ, nilpotent for every controllable pair (F_hⁿ = 0).
   r1 = sup{r ≤ r0 : max_{j=1..n−1} ‖d(−ln r0) F_h^j d(ln r)‖ ≤ 1} (P-induced norms;
   :func:`~homdisc_cli.certificate.radii.lower_minus_radius`, monotone in r) guarantees
   ‖F_h^j x‖_d ≤ r0 for j < n whenever ‖x‖_d ≤ r1, hence x_{k+n} = F_hⁿ x_k = 0. With
   c = max_j ‖d(−ln r0) F_h^j d(ln r0)‖ and the lower dilation rate β
   (‖d(s)‖ ≤ e^{βs} for s ≤ 0) the closed form r0·min(1, c^{−1/β}) ≤ r1 is reported too.
2. Outside the ball: y_0 = d(ln r) v on a geometric grid of r ∈ [r1, hi] (μ < 0; the grid
   goes below lo when r1 < lo, so that it meets the ball) or [lo, hi] (μ > 0) times
   the P-sphere samples v, y_{i+1} = the consistent step of the real sampled plant
   (:meth:`homdisc_cli.schemes.sampling.Sampler.z`), and k* = the smallest k with
   max ‖y_k‖_d / r < 1 on the grid, refined off the grid by Nelder–Mead from the worst
   points. A strict decrease of ‖x‖_d over k* samples on the compact range, with the
   deadbeat ball inside it, gives entry into the ball and then x = 0 after n more samples.
   For μ > 0 there is no ball: the decrease is certified on [lo, hi] only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core import constants as _C
from ..errors import AssumptionError, HomdiscError
from ..schemes.sampling import Sampler
from .driver import DEFAULTS, sphere_samples
from .radii import lower_minus_radius
from .result import first_k

__all__ = ["GeneralCertificate", "certify_general", "check_general", "deadbeat_radius",
           "default_radius_range", "ratio_after", "DEFAULT_RANGE_FACTORS"]

#: the default operating range of ‖x‖_d: these factors times ‖x0‖_d (or times 1)
DEFAULT_RANGE_FACTORS = (1e-6, 1e6)
#: states iterated together (cache-sized arrays)
_CHUNK_STATES = 1 << 15
#: Nelder–Mead refinement: number of starts and evaluations per start
REFINE_STARTS = 4
REFINE_EVALS = 100
#: Nelder–Mead's stopping tolerances of the refinement (in log ‖x‖_d and in the ratio)
REFINE_XATOL, REFINE_FATOL = 1e-10, 1e-14


def check_general(design) -> None:
    """Raise :class:`AssumptionError` unless ``design`` is a single-input, controllable,
    μ ≠ 0 design (A need not be nilpotent).

    Parameters
    ----------
    design : Design

    Raises
    ------
    AssumptionError
    """
    if design.m != 1:
        raise AssumptionError(
            f"certify: a plant that is not an integrator chain is certified for a single input "
            f"(m = 1), got m = {design.m}")
    if design.n_tilde != design.n:
        raise AssumptionError("certify: (A, B) is not controllable")
    if design.mu == 0:
        raise AssumptionError("certify: mu must be nonzero (mu = 0 is linear feedback)")


def deadbeat_radius(mu: float, rho: float, n: int, h: float) -> float:
    """r0 = (|μ|ρnh)^{1/|μ|} (μ < 0): the continuous loop from ‖x‖_d ≤ r0 reaches 0 within
    nh (settling time ‖x‖_d^{−μ}/(|μ|ρ), Theorem 3), so Q_{nh}(‖x‖_d) = 0 there.

    Parameters
    ----------
    mu, rho : float
    n : int
    h : float

    Returns
    -------
    float
    """
    if not mu < 0:
        raise HomdiscError("certify: the deadbeat ball exists for mu < 0 only")
    a = abs(mu)
    return float(math.exp(math.log(a * rho * n * h) / a))


def default_radius_range(design, x0=None) -> tuple[float, float]:
    """[1e-6, 1e6]·‖x0‖_d (x0 given and nonzero), else [1e-6, 1e6].

    Parameters
    ----------
    design : Design
    x0 : array_like, optional

    Returns
    -------
    (float, float)
    """
    lo, hi = DEFAULT_RANGE_FACTORS
    if x0 is not None:
        with np.errstate(over="ignore"):
            r = float(design.dil.norm(np.asarray(x0, dtype=float)))
        if math.isfinite(r) and r > 0:
            return lo * r, hi * r
    return lo, hi


def _ratios(sampler: Sampler, Y: np.ndarray, R: np.ndarray, k_max: int) -> np.ndarray:
    """‖y_k‖_d / r for k = 1..k_max (k_max, N); +inf once a state is not finite."""
    dil = sampler.design.dil
    out = np.empty((k_max, Y.shape[0]))
    bad = np.zeros(Y.shape[0], dtype=bool)
    for k in range(k_max):
        with np.errstate(all="ignore"):
            Y = sampler.z(Y)
            bad |= ~np.all(np.isfinite(Y), axis=1)
            Y[bad] = 0.0
            nr = dil.norm(Y)
        out[k] = np.where(bad | ~np.isfinite(nr), np.inf, nr / R)
    return out


def ratio_after(sampler: Sampler, x, k: int) -> float:
    """‖y_k‖_d / ‖x‖_d after k consistent steps of the real sampled plant from x (+inf when
    the trajectory leaves the floating-point range).

    Parameters
    ----------
    sampler : Sampler
    x : array_like
        (n,) nonzero state.
    k : int

    Returns
    -------
    float
    """
    x = np.asarray(x, dtype=float)[None]
    r = float(sampler.design.dil.norm(x[0]))
    if not (r > 0 and math.isfinite(r)):
        raise HomdiscError("certify: ratio_after needs a nonzero finite state")
    return float(_ratios(sampler, x, np.array([r]), int(k))[-1, 0])


@dataclass
class GeneralCertificate:
    """The certificate of a non-nilpotent single-input plant at one h (see the module)."""

    n: int
    mu: float
    rho: float
    h: float
    radius_range: tuple[float, float]
    range_source: str
    F_nilpotency_residual: float
    deadbeat: dict[str, Any] | None
    radii: np.ndarray  # (D,) grid of ‖x‖_d
    worst: np.ndarray  # (k_max, D) max over the sphere samples of ‖y_k‖_d / r
    sphere_points: int
    k_max: int
    seed: int
    refined: dict[str, Any] | None = None
    x0_hnorm: float | None = None
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def kstar(self) -> int | None:
        """Smallest k with every grid value < 1 (None: none ≤ k_max)."""
        return first_k(self.k_ok, self.k_max)

    def k_ok(self, k: int) -> bool:
        """Whether every grid value at step k is < 1.

        Parameters
        ----------
        k : int
            Number of steps, 1..k_max.
        """
        w = self.worst[k - 1]
        return bool(np.all(np.isfinite(w)) and np.all(w < 1.0))

    @property
    def holds(self) -> bool:
        """k* found on the grid and the refined worst value still < 1."""
        if self.kstar is None:
            return False
        return self.refined is None or bool(self.refined["worst"] < 1.0)

    def verdict(self) -> str:
        lo, hi = self.radius_range
        g0 = float(self.radii[0])
        ks = self.kstar
        db = self.deadbeat
        where = f"at h = {self.h:g} on {lo:.4g} ≤ ‖x‖_d ≤ {hi:.4g}"
        if not self.holds:
            if ks is None:
                why = f"no k ≤ {self.k_max} with max ‖y_k‖_d/‖y_0‖_d < 1 on the grid"
            else:
                why = (f"k* = {ks} on the grid, but the refinement off the grid found "
                       f"{self.refined['worst']:.6g} ≥ 1 at ‖x‖_d = "
                       f"{self.refined['r_at_worst']:.4g}")
            return f"The certificate does NOT hold {where}: {why}."
        margin = 1.0 - max(float(np.max(self.worst[ks - 1])),
                           self.refined["worst"] if self.refined else 0.0)
        text = (f"Holds {where} (this h only: the sampled plant is not homogeneous). "
                f"Grid evidence: ‖x‖_d decreases strictly over k* = {ks} samples from every "
                f"grid state with {g0:.4g} ≤ ‖x‖_d ≤ {hi:.4g} (worst ratio "
                f"{1 - margin:.6g}, refined off the grid; evidence, not a proof).")
        if db is not None:
            text += (f" Proof (up to rounding): from ‖x‖_d ≤ r1 = {db['r1']:.4g} the state is "
                     f"exactly 0 after {self.n} samples (deadbeat of the real sampled plant)")
            text += (f"; the grid reaches down to r1{' (below lo)' if g0 < lo else ''}, "
                     f"so every state with ‖x‖_d ≤ {hi:.4g} reaches x = 0 in finite time.")
        else:
            text += (f" Below ‖x‖_d = {lo:.4g} nothing is claimed (μ > 0: no deadbeat "
                     "ball); above, the decrease holds until the state leaves the range.")
        return text

    def to_dict(self) -> dict[str, Any]:
        ks = self.kstar
        per_k = []
        for k in range(1, self.k_max + 1):
            w = self.worst[k - 1]
            fin = np.isfinite(w)
            i = int(np.argmax(np.where(fin, w, -np.inf))) if np.any(fin) else 0
            per_k.append({
                "k": k,
                "worst": float(np.max(w)) if np.all(fin) else None,
                "r_at_worst": float(self.radii[i]),
                "all_below_one": self.k_ok(k),
            })
        worst = float(np.max(self.worst[ks - 1])) if ks is not None else None
        if self.refined is not None and worst is not None:
            worst = max(worst, float(self.refined["worst"]))
        return {
            "plant": "general",
            "n": self.n,
            "mu": self.mu,
            "rho": self.rho,
            "h": self.h,
            "radius_range": [float(v) for v in self.radius_range],
            "radius_range_source": self.range_source,
            "x0_hnorm": self.x0_hnorm,
            "F_nilpotency_residual": self.F_nilpotency_residual,
            "deadbeat": self.deadbeat,
            "grid": {"radius_points": int(self.radii.size), "r_min": float(self.radii[0]),
                     "r_max": float(self.radii[-1]), "sphere_points": self.sphere_points,
                     "seed": self.seed},
            "kstar": {
                "found": ks,
                "worst": worst,
                "margin": None if worst is None else 1.0 - worst,
                "k_max": self.k_max,
                "sphere_points": self.sphere_points,
                "seed": self.seed,
                "per_k": per_k,
                "refined": self.refined,
            },
            "holds": self.holds,
            "verdict": self.verdict(),
            "timings": dict(self.timings),
        }


def _refine(sampler: Sampler, k: int, starts: list[tuple[float, np.ndarray]],
            lnr_lo: float, lnr_hi: float) -> dict[str, Any]:
    """Nelder–Mead maximization of ‖y_k‖_d / r over (ln r, direction) from the worst grid
    points; ln r is clamped to the grid's range, the direction normalized in the P-norm."""
    from scipy.optimize import minimize

    dil = sampler.design.dil
    P = dil.P

    def state(p):
        lnr = min(max(float(p[0]), lnr_lo), lnr_hi)
        v = np.asarray(p[1:], dtype=float)
        nv = math.sqrt(max(float(v @ P @ v), 0.0))
        if not nv > 0:
            v, nv = np.eye(v.size)[0], math.sqrt(P[0, 0])
        return lnr, dil.d(lnr) @ (v / nv)

    def neg(p):
        lnr, x = state(p)
        val = ratio_after(sampler, x, k)
        return -val if math.isfinite(val) else -_C.HUGE

    best, best_r, evals = -math.inf, None, 0
    for lnr, v in starts:
        res = minimize(neg, np.concatenate([[lnr], v]), method="Nelder-Mead",
                       options={"maxfev": REFINE_EVALS, "xatol": REFINE_XATOL,
                                "fatol": REFINE_FATOL})
        evals += int(res.nfev)
        val = -float(res.fun)
        if val > best:
            best, best_r = val, math.exp(state(res.x)[0])
    return {"k": k, "starts": len(starts), "evaluations": evals, "worst": best,
            "r_at_worst": best_r, "method": "Nelder-Mead from the worst grid points "
            "(ln‖x‖_d clamped to the grid range, direction P-normalized)"}


def certify_general(
    design,
    h: float,
    radius_range: tuple[float, float] | None = None,
    x0=None,
    radius_points: int = DEFAULTS["delta_points"],
    sphere_points: int = DEFAULTS["sphere_points"],
    k_max: int = DEFAULTS["k_max"],
    seed: int = DEFAULTS["seed"],
    refine: bool = True,
    progress: Callable[[int, int], None] | None = None,
) -> GeneralCertificate:
    """The certificate of a single-input design whose A need not be nilpotent, at the
    sampling period ``h`` on the range ``radius_range`` of ‖x‖_d (module docstring).

    Parameters
    ----------
    design : Design
        Single input, (A, B) controllable, μ ≠ 0.
    h : float
        The sampling period (the certificate holds at this h only).
    radius_range : (float, float), optional
        [lo, hi] of ‖x‖_d (default :func:`default_radius_range`).
    x0 : array_like, optional
        Initial state (for the default range and the report).
    radius_points, sphere_points, k_max, seed : int
        Grid sizes, largest k, seed of the sphere samples.
    refine : bool
        Refine the worst grid points off the grid (Nelder–Mead).
    progress : callable, optional
        ``progress(done, total)`` per chunk of radii.

    Returns
    -------
    GeneralCertificate

    Raises
    ------
    AssumptionError, HomdiscError
    """
    t0 = time.perf_counter()
    check_general(design)
    for name, val, low in (("delta_points", radius_points, 2), ("sphere_points", sphere_points, 1),
                           ("k_max", k_max, 1)):
        if int(val) != val or val < low:
            raise HomdiscError(f"certify: {name} must be an integer >= {low} (got {val})")
    h = float(h)
    if not (h > 0 and math.isfinite(h)):
        raise HomdiscError(f"certify: h must be a positive number (got {h})")
    source = "given (certify.radius_range)"
    if radius_range is None:
        radius_range = default_radius_range(design, x0)
        source = ("default: [1e-6, 1e6] × ‖x0‖_d" if x0 is not None
                  and radius_range != DEFAULT_RANGE_FACTORS else "default: [1e-6, 1e6]")
    lo, hi = (float(v) for v in radius_range)
    if not (0 < lo < hi and math.isfinite(hi)):
        raise HomdiscError(f"certify.radius_range: must be 0 < lo < hi, finite (got [{lo}, {hi}])")
    n, mu, rho = design.n, float(design.mu), float(design.rho)
    dil = design.dil
    sampler = Sampler(design, h)
    deadbeat = None
    g_lo = lo
    if mu < 0:
        r0 = deadbeat_radius(mu, rho, n, h)
        r1 = lower_minus_radius(sampler.Fh, dil, r0)
        D0, D0i = dil.d(-math.log(r0)), dil.d(math.log(r0))
        c = max((float(dil.opnorm(D0 @ np.linalg.matrix_power(sampler.Fh, j) @ D0i))
                 for j in range(1, n)), default=0.0)
        beta = float(design.beta)
        r1_closed = r0 * min(1.0, c ** (-1.0 / beta)) if c > 0 else r0
        deadbeat = {
            "r0": r0, "r1": r1, "c": c, "beta": beta, "r1_closed_form": r1_closed,
            "F_nilpotency_residual": float(sampler.F_nilpotency_residual),
            "statement": (
                f"For ‖x‖_d ≤ r0 = (|μ|ρnh)^(1/|μ|) = {r0:.6g} the continuous loop reaches 0 "
                f"within nh, so the consistent input is the deadbeat input "
                f"u = −e_nᵀW_h⁻¹A_hⁿx of the real sampled plant and x⁺ = F_h x with F_hⁿ = 0. "
                f"Every x with ‖x‖_d ≤ r1 = {r1:.6g} keeps ‖F_h^j x‖_d ≤ r0 for j < n "
                f"(max_j ‖d(−ln r0)F_h^j d(ln r1)‖ ≤ 1; closed-form bound r0·min(1, c^(−1/β)) "
                f"= {r1_closed:.6g} with c = {c:.6g}, β = {beta:.6g}), hence x_(k+n) = 0 "
                "exactly. A proof up to rounding (‖F_hⁿ‖ = "
                f"{sampler.F_nilpotency_residual:.3g} in the P-norm)."),
        }
        # the grid meets the deadbeat ball: from r1 up (also below lo, so that the
        # decrease leads into the ball); a range inside the ball needs no grid, but a
        # few radii below hi are still checked
        g_lo = min(r1, hi / 2.0)
    radii = np.geomspace(g_lo, hi, int(radius_points))
    radii[0], radii[-1] = g_lo, hi
    V = sphere_samples(dil.P, int(sphere_points), int(seed))
    N = V.shape[0]
    worst = np.zeros((int(k_max), radii.size))
    arg = np.zeros((int(k_max), radii.size), dtype=int)
    rows = max(1, _CHUNK_STATES // N)
    starts = list(range(0, radii.size, rows))
    t_grid = time.perf_counter()
    for ci, a in enumerate(starts):
        rr = radii[a:a + rows]
        Y = np.einsum("rij,vj->rvi", dil.d(np.log(rr)), V).reshape(-1, n)
        R = np.repeat(rr, N)
        W = _ratios(sampler, Y, R, int(k_max)).reshape(int(k_max), rr.size, N)
        worst[:, a:a + rows] = W.max(axis=2)
        arg[:, a:a + rows] = W.argmax(axis=2)
        if progress is not None:
            progress(ci + 1, len(starts))
    t_traj = time.perf_counter()
    x0_hnorm = None
    if x0 is not None:
        with np.errstate(over="ignore"):
            x0_hnorm = float(dil.norm(np.asarray(x0, dtype=float)))
    cert = GeneralCertificate(
        n=n, mu=mu, rho=rho, h=h, radius_range=(lo, hi), range_source=source,
        F_nilpotency_residual=float(sampler.F_nilpotency_residual), deadbeat=deadbeat,
        radii=radii, worst=worst, sphere_points=int(sphere_points), k_max=int(k_max),
        seed=int(seed), x0_hnorm=x0_hnorm)
    ks = cert.kstar
    if refine and ks is not None:
        w = worst[ks - 1]
        top = np.argsort(w)[::-1][:REFINE_STARTS]
        st = [(float(np.log(radii[i])), V[arg[ks - 1, i]]) for i in top]
        cert.refined = _refine(sampler, ks, st, float(np.log(radii[0])), float(np.log(hi)))
    t_end = time.perf_counter()
    cert.timings = {"grid_s": t_grid - t0, "trajectories_s": t_traj - t_grid,
                    "refine_s": t_end - t_traj, "total_s": t_end - t0}
    return cert
