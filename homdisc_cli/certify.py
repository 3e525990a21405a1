"""Numerical certificate of Theorem thm:consistency (SPEC §7, §8). No I/O.

What is computed, for a design under Assumption 1 (single input, A nilpotent, (A, B)
controllable, μ ≠ 0), at the base step h₀ (ĥ = 1/(|μ|ρn) of eq:hat_h by default):

1. F_{h₀}, L_{h₀} (eq:Lh_Fh) and the nilpotency residual ‖F_{h₀}^n‖ (P-norm).
2. The radius of Lemma lem:hom_con_discr and r* of Theorem thm:consistency:

   - μ < 0: r̲⁻ = sup{r ∈ (0, 1] : max_{i=1..n} ‖F_ĥ^{i−1} d(ln r)‖ ≤ 1}, r* = (r̲⁻)^μ.
     The i = 1 term is ‖d(ln r)‖ ≤ 1 for every r ≤ 1 (monotone dilation); the paper's
     strict "< 1" makes r̲⁻ a supremum, which is what is reported.
   - μ > 0: r̄⁺ = (1 + 1e-6) · min{r : Σ_{i=1..n} ‖d(−ln r) F_ĥ^{i−1} L_ĥ‖ ≤ 1}, a valid
     upper bound of max_{‖v_i‖≤1} ‖Σ F_ĥ^{i−1} L_ĥ v_i‖_d (triangle inequality and
     ‖d(s)‖ ≤ 1 for s ≤ 0); r* = (r̄⁺)^μ. It is reported as a bound.

   Both functions of r are monotone — φ(r) = max_i ‖F^{i−1} d(ln r)‖ is nondecreasing and
   ψ(r) = Σ_i ‖d(−ln r) F^{i−1} L‖ nonincreasing, because ‖d(s)‖ ≤ 1 for s ≤ 0 in the
   P-norm (P G_d + G_dᵀ P ≻ 0) — so a bracket + bisection on ln r is exact up to its
   tolerance. The side of the bracket kept is the one on which the defining inequality
   holds (a smaller r̲⁻, a larger r̄⁺); both make r* larger, i.e. more δ get checked.
3. The k* = 1 test of Remark rem:feas (with the misprint of SPEC §12.1 fixed):
   Δ(δ) = P − M_{δĥ}(1)ᵀ P M_{δĥ}(1) on a geometric grid of [f·r*, r*]; k* = 1 holds
   on the grid iff λ_min(Δ(δ)) > 0 at every grid point (λ_min → 0 as δ → 0 is
   expected: M_{δĥ}(1) → I).
4. The k* > 1 test: Θ_k(δ, v)v of eq:Theta is the closed-loop consistent trajectory
   y_0 = v, y_{k+1} = M_{δĥ}(‖y_k‖_d) y_k (Lemma lem:sol_discr). It is iterated for
   k = 1..k_max from seeded, P-normalized sphere samples (the same for every δ) plus,
   for each δ, the unit vector that maximizes ‖M_{δĥ}(1)v‖ (the worst k = 1 direction),
   for all samples and all δ at once; per k the worst ‖Θ_k v‖_d overall and per δ.
   The smallest k with every value < 1 is the k* found (k = 1 also needs the exact
   λ_min test), its worst value is the margin.

A verdict from a grid is evidence, not a proof: the wording is "holds on the grid".

Implementation notes. The per-δ matrices come from the base ones through the dilation
identities of the proof of Lemma lem:hom_z, F_{e^{−μs}h} = d(s) F_h d(−s) and
L_{e^{−μs}h} = d(s) L_h d(−s), so that only one ZOH is computed. The trajectories are
iterated in the eigen-coordinates of G_d (real and simple under Assumption 1), where
d(s) is diagonal: one vectorized Newton solve of ‖d(−s)y‖ = 1 per step gives both
ln‖y‖_d and the projection d(−s)y needed by Q_{nδĥ} (Corollary cor:hom_solution).
A trajectory that reaches 0 (μ < 0) keeps the value 0; one that leaves the floating
point range or produces NaN is counted as diverged and gets the value +inf (it fails).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import HomdiscError
from .flow import Flow
from .sampling import Sampler

__all__ = [
    "AssumptionError",
    "Radius",
    "Certificate",
    "certify_design",
    "check_assumptions",
    "lower_minus_radius",
    "upper_plus_radius",
    "sphere_samples",
    "delta_grid",
    "theta_norms",
    "DEFAULTS",
]

#: grid sizes and k_max of SPEC §13 (``certify:`` section of the spec)
DEFAULTS = dict(delta_points=200, sphere_points=2000, k_max=10, seed=0, delta_min_fraction=1e-3)

#: r̄⁺ is enlarged by this factor so that it strictly exceeds the max (Lemma 3, item 3)
UPPER_PLUS_ENLARGE = 1e-6
#: rows where eps·κ(δ) of the direct formula exceeds this use the quadrature form of ũ_h
QUAD_SWITCH = 1e-12
#: largest δ_eff = δ‖y‖_d^μ at which the quadrature form is used
QUAD_DELTA_MAX = 0.2
#: most Gauss–Legendre nodes of the quadrature form (chosen per design, see _Kernel)
QUAD_NODES_MAX = 16
#: a Newton step (of ln‖y‖_d) smaller than this ends the iteration (see _Kernel._newton)
NEWTON_ACCEPT = 3e-9
#: safety factor of the rounding estimate of ‖Θ_k v‖_d (see Certificate.rounding)
ROUNDING_SAFETY = 16.0
#: relative tolerance of the bisection on ln r
RADIUS_TOL = 1e-12
#: states with max |coordinate| below e^{_LOG_ZERO} are treated as the origin
_LOG_ZERO = -650.0
#: states with max |coordinate| above e^{_LOG_HUGE} are treated as diverged
_LOG_HUGE = 650.0
#: number of states (δ rows × samples) iterated together (keeps arrays cache-sized)
_CHUNK_STATES = 1 << 15


class AssumptionError(HomdiscError):
    """The plant/design is outside the assumptions under which the certificate applies."""


# ----------------------------------------------------------------------------- results


@dataclass
class Radius:
    """The radius of Lemma lem:hom_con_discr that defines r*."""

    name: str  # "r_lower_minus" | "r_upper_plus_bound"
    value: float
    is_bound: bool
    description: str

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "value": self.value,
            "is_bound": self.is_bound,
            "description": self.description,
        }


@dataclass
class Certificate:
    """Everything :func:`certify_design` computed; ``to_dict()`` gives SPEC §14 keys.

    δ values are in units of ĥ (the sampling step is δĥ), whatever the base step.
    """

    n: int
    mu: float
    rho: float
    hhat: float
    base_step: float
    r_star: float
    radius: Radius
    F_nilpotency_residual: float
    deltas: np.ndarray  # (N_δ,)
    lambda_min: np.ndarray  # (N_δ,) λ_min(Δ(δ))
    M_norm: np.ndarray  # (N_δ,) ‖M_{δĥ}(1)‖ (P-induced)
    kappa: np.ndarray  # (N_δ,) ‖F_{δĥ}‖ + ‖L_{δĥ}‖ (P-induced): cancellation factor
    worst: np.ndarray  # (k_max, N_δ) max over samples of ‖Θ_k(δ, v)v‖_d
    diverged: np.ndarray  # (k_max, N_δ) number of diverged samples
    delta_points: int
    sphere_points: int
    k_max: int
    seed: int
    delta_min_fraction: float
    radius_at_h: dict | None = None
    extra_points_per_delta: int = 1
    timings: dict = field(default_factory=dict)

    # ---- k* = 1 (exact over the sphere at each grid δ)
    @property
    def k1_holds(self) -> bool:
        return bool(np.all(self.lambda_min > 0))

    @property
    def k1_index_at_min(self) -> int:
        return int(np.argmin(self.lambda_min))

    @property
    def lambda_min_min(self) -> float:
        return float(self.lambda_min[self.k1_index_at_min])

    @property
    def delta_at_min(self) -> float:
        return float(self.deltas[self.k1_index_at_min])

    @property
    def k1_fail_deltas(self) -> np.ndarray:
        return self.deltas[~(self.lambda_min > 0)]

    # ---- k > 1 (sampled)
    @property
    def per_k_worst(self) -> np.ndarray:
        """(k_max,) max over δ and samples of ‖Θ_k v‖_d (+inf if any diverged)."""
        return np.max(self.worst, axis=1)

    @property
    def per_k_delta_at_worst(self) -> np.ndarray:
        return self.deltas[np.argmax(self.worst, axis=1)]

    def rounding(self, k: int) -> np.ndarray:
        """(N_δ,) estimate of the rounding error of ‖Θ_k v‖_d: ROUNDING_SAFETY·k·eps·κ(δ),
        κ(δ) = ‖F_{δĥ}‖ + ‖L_{δĥ}‖ (the two terms of M_{δĥ} cancel as δ → 0, where both
        grow like δ^{−(n−1)} while M_{δĥ} → I)."""
        return ROUNDING_SAFETY * k * np.finfo(float).eps * self.kappa

    def unresolved(self, k: int) -> np.ndarray:
        """Grid points where max ‖Θ_k v‖_d < 1 but by less than the rounding estimate."""
        w = self.worst[k - 1]
        return (w < 1.0) & (w >= 1.0 - self.rounding(k))

    def k_ok(self, k: int) -> bool:
        """Every grid value ‖Θ_k v‖_d < 1 by more than its rounding estimate (k = 1 also
        needs λ_min(Δ) > 0)."""
        ok = bool(np.all(self.worst[k - 1] < 1.0 - self.rounding(k)))
        return ok and (self.k1_holds if k == 1 else True)

    @property
    def kstar(self) -> int | None:
        for k in range(1, self.k_max + 1):
            if self.k_ok(k):
                return k
        return None

    @property
    def margin(self) -> float | None:
        k = self.kstar
        return None if k is None else float(self.per_k_worst[k - 1])

    @property
    def holds(self) -> bool:
        return self.kstar is not None

    def set_sampling_period(self, h: float) -> None:
        """Fill ``radius_at_h``: the radius of Lemma lem:hom_con_discr for the sampling
        period h, r·(ĥ/h)^{1/μ} (Lemma lem:hom_z)."""
        h = float(h)
        self.radius_at_h = {
            "h": h,
            "value": self.radius.value * (self.hhat / h) ** (1.0 / self.mu),
            "meaning": (
                "‖x0‖_d ≤ value ⇒ x_k = 0 for all k ≥ n (Lemma lem:hom_con_discr, item 1)"
                if self.mu < 0
                else "‖x_k‖_d ≤ value for all k ≥ n, from any x0 (Lemma lem:hom_con_discr, "
                "item 3; from the bound r̄⁺)"
            ),
        }

    def decrease_ratio(self, k: int) -> np.ndarray:
        """(1 − max_v ‖Θ_k v‖_d) / (1 − ‖x(kδĥ)‖_d of the continuous loop) per δ: 1 when
        the sampled loop decreases the norm as fast as the continuous one, ≤ 0 where it
        does not decrease it at all."""
        from .certify_plots import continuous_reference

        cont = continuous_reference(self.mu, self.n, k, self.deltas)
        with np.errstate(invalid="ignore", over="ignore"):
            return (1.0 - self.worst[k - 1]) / (1.0 - cont)

    @property
    def grid_text(self) -> str:
        return f"{self.delta_points} δ × {self.sphere_points} sphere points"

    @property
    def verdict(self) -> str:
        lo, hi = float(self.deltas[0]), float(self.deltas[-1])
        rng = f"δ ∈ [{lo:.3g}, {hi:.4g}] (r* = {self.r_star:.4g}; step δĥ, ĥ = {self.hhat:.4g})"
        k = self.kstar
        if self.k1_holds:
            ratio = self.lambda_min / self.deltas
            j = int(np.argmin(ratio))
            k1 = (
                f"k* = 1: λ_min(Δ(δ)) > 0 at all {self.delta_points} grid points "
                f"(smallest {self.lambda_min_min:.3g} at δ = {self.delta_at_min:.3g}; "
                f"λ_min → 0 as δ → 0 is expected, min λ_min/δ = {ratio[j]:.3g} at "
                f"δ = {self.deltas[j]:.3g})"
            )
        else:
            bad = self.k1_fail_deltas
            k1 = (
                f"k* = 1 fails: λ_min(Δ(δ)) ≤ 0 at {bad.size} of {self.delta_points} grid points "
                f"(δ ∈ [{bad.min():.3g}, {bad.max():.3g}], smallest λ_min "
                f"{self.lambda_min_min:.3g} at δ = {self.delta_at_min:.3g})"
            )
        if k is not None:
            what = "finite-time" if self.mu < 0 else "nearly fixed-time"
            return (
                f"The consistency condition of Theorem thm:consistency holds on a grid of "
                f"{self.grid_text} with k* = {k} (max ‖Θ_{k}(δ,v)v‖_d = {self.margin:.6g} < 1), "
                f"{rng}; {k1}. The consistent discretization keeps {what} stability on this "
                f"grid; this is numerical evidence on a grid, not a proof."
            )
        best = int(np.argmin(self.per_k_worst)) + 1
        div = int(self.diverged.sum())
        dtext = f"; {div} sampled trajectories diverged" if div else ""
        unres = [k for k in range(1, self.k_max + 1)
                 if np.any(self.unresolved(k)) and np.all(self.worst[k - 1] < 1.0)]
        utext = (
            f"; for k = {', '.join(map(str, unres))} every value is < 1 but at some small δ "
            "by less than the rounding estimate (raise certify.delta_min_fraction)"
            if unres else ""
        )
        return (
            f"The consistency condition of Theorem thm:consistency does not hold on a grid of "
            f"{self.grid_text} for any k ≤ k_max = {self.k_max}, {rng}: for every k some grid "
            f"point has ‖Θ_k(δ,v)v‖_d ≥ 1 (smallest worst value {self.per_k_worst[best - 1]:.6g} "
            f"at k = {best}){dtext}{utext}; {k1}. No k* was found up to k_max."
        )

    def to_dict(self) -> dict:
        per_k = []
        for k in range(1, self.k_max + 1):
            ratio = self.decrease_ratio(k)
            j = int(np.nanargmin(np.where(np.isnan(ratio), np.inf, ratio)))
            per_k.append(
                {
                    "k": k,
                    "worst": _finite_or_none(self.per_k_worst[k - 1]),
                    "delta_at_worst": float(self.per_k_delta_at_worst[k - 1]),
                    "all_below_one": self.k_ok(k),
                    "unresolved_points": int(np.sum(self.unresolved(k))),
                    "diverged": int(self.diverged[k - 1].sum()),
                    "decrease_ratio_min": _finite_or_none(ratio[j]),
                    "delta_at_decrease_ratio_min": float(self.deltas[j]),
                }
            )
        return {
            "n": self.n,
            "mu": self.mu,
            "rho": self.rho,
            "hhat": self.hhat,
            "base_step": self.base_step,
            "r_star": self.r_star,
            "radius": self.radius.to_dict(),
            "radius_at_h": self.radius_at_h,
            "F_nilpotency_residual": self.F_nilpotency_residual,
            "delta_grid": {
                "min": float(self.deltas[0]),
                "max": float(self.deltas[-1]),
                "points": self.delta_points,
                "spacing": "geometric",
                "min_fraction_of_r_star": self.delta_min_fraction,
                "units": "hhat (sampling step = delta * hhat)",
            },
            "k1": {
                "holds": self.k1_holds,
                "lambda_min_min": self.lambda_min_min,
                "delta_at_min": self.delta_at_min,
                "lambda_min_over_delta_min": float(np.min(self.lambda_min / self.deltas)),
                "delta_at_lambda_min_over_delta_min": float(
                    self.deltas[int(np.argmin(self.lambda_min / self.deltas))]
                ),
                "M_norm_max": float(np.max(self.M_norm)),
                "cancellation_factor_max": float(np.max(self.kappa)),
                "delta_at_M_norm_max": float(self.deltas[int(np.argmax(self.M_norm))]),
                "failing_points": int(self.k1_fail_deltas.size),
            },
            "kstar": {
                "found": self.kstar,
                "margin": self.margin,
                "delta_points": self.delta_points,
                "sphere_points": self.sphere_points,
                "extra_points_per_delta": self.extra_points_per_delta,
                "k_max": self.k_max,
                "seed": self.seed,
                "per_k": per_k,
            },
            "verdict": self.verdict,
            "holds": self.holds,
        }


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


# ----------------------------------------------------------------------------- checks


def check_assumptions(design) -> None:
    """Raise :class:`AssumptionError` (naming the failing assumption) unless the design is
    under Assumption 1 with μ ≠ 0, the setting of Theorem thm:consistency."""
    if design.m != 1:
        raise AssumptionError(
            f"certify: Assumption 1 requires a single input (m = 1), got m = {design.m}; "
            "multi-input plants (Assumption 2) are certified block by block"
        )
    if not design.nilpotent:
        raise AssumptionError(
            "certify: Assumption 1 fails: A is not nilpotent "
            f"(relative residual ‖A^n‖ = {design.nilpotency_residual:.3g})"
        )
    if design.n_tilde != design.n:
        raise AssumptionError("certify: Assumption 1 fails: (A, B) is not controllable")
    if design.mu == 0:
        raise AssumptionError("certify: mu must be nonzero (mu = 0 is linear feedback)")
    dil = design.dil
    if not (dil.eigen_ok and dil.real):
        raise AssumptionError(
            "certify: G_d has no real, well-conditioned eigendecomposition "
            "(impossible under Assumption 1; check A, B)"
        )


# ----------------------------------------------------------------------------- radii


def _opnorms(dil, Ms: np.ndarray) -> np.ndarray:
    """P-induced operator norms of a stack of matrices (K, n, n)."""
    T = np.einsum("ij,kjl,lm->kim", dil.Ph, Ms, dil.Pmh)
    return np.linalg.norm(T, ord=2, axis=(1, 2))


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
    units as rho0 (divide by rho0 for the ĥ convention)."""
    n = F.shape[0]
    powers = [np.linalg.matrix_power(F, i) for i in range(1, n)]
    if not powers:
        return rho0
    Dm = dil.d(-math.log(rho0))
    Fs = np.stack([Dm @ Fi for Fi in powers])

    def phi_ok(lnr: float) -> bool:
        M = np.einsum("kij,jl->kil", Fs, dil.d(lnr))
        return bool(np.max(_opnorms(dil, M)) <= 1.0)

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
    with Σ_{i=1..n} ‖d(−ln r) F^{i−1} L d(ln rho0)‖ ≤ 1 — a bound (SPEC §7)."""
    n = F.shape[0]
    Dp = dil.d(math.log(rho0))
    terms = np.stack([np.linalg.matrix_power(F, i) @ L @ Dp for i in range(n)])

    def psi_ok(lnr: float) -> bool:
        M = np.einsum("ij,kjl->kil", dil.d(-lnr), terms)
        return bool(np.sum(_opnorms(dil, M)) <= 1.0)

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


def sphere_samples(P: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` points of the unit P-sphere {‖v‖ = 1}: v = P^{−1/2} g/|g|, g ~ N(0, I)
    from ``numpy.random.default_rng(seed)`` (deterministic)."""
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    w, U = np.linalg.eigh(0.5 * (P + P.T))
    Pmh = (U / np.sqrt(w)) @ U.T
    g = np.random.default_rng(seed).standard_normal((count, n))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    v = g @ Pmh.T
    # renormalize in the P-norm (removes the rounding of P^{-1/2})
    v /= np.sqrt(np.einsum("ki,ij,kj->k", v, P, v))[:, None]
    return v


def delta_grid(r_star: float, points: int, min_fraction: float) -> np.ndarray:
    """Geometric grid of [min_fraction·r*, r*] with ``points`` points, ending at r*."""
    if points < 2:
        raise HomdiscError("certify: delta_points must be >= 2")
    if not 0 < min_fraction < 1:
        raise HomdiscError("certify: delta_min_fraction must lie in (0, 1)")
    g = np.geomspace(min_fraction * r_star, r_star, points)
    g[-1] = r_star
    return g


# ----------------------------------------------------------------------------- kernel


class _Kernel:
    """One step of Θ_k for all δ and samples at once, in eigen-coordinates of G_d.

    A state y ∈ ℝⁿ is stored as c = V⁻¹y, as a list of n arrays of shape (D, N)
    (δ, sample): elementwise arithmetic on contiguous arrays, with the n×n algebra written
    out (n is small), is several times faster than batched matrix products here.
    In these coordinates d(s) = diag(e^{λs}) and ‖y‖² = cᵀHc with H = VᵀPV.
    """

    def __init__(self, design, flow: Flow, base: Sampler, deltas: np.ndarray):
        dil = design.dil
        self.dil = dil
        self.n, self.mu, self.rho = design.n, design.mu, design.rho
        n = self.n
        self.lam = dil.lam.astype(float)
        V, Vinv = dil.V, dil.Vinv
        self.V, self.Vinv = V, Vinv
        H = V.T @ dil.P @ V
        Hp = V.T @ dil.PG @ V
        # products z_i z_j (i ≤ j) with their weights in f = zᵀHz and g = zᵀ(HΛ+ΛH)z
        self.pairs = [
            (i, j, (1.0 if i == j else 2.0) * H[i, j], (1.0 if i == j else 2.0) * Hp[i, j])
            for i in range(n)
            for j in range(i, n)
        ]
        hhat = 1.0 / (abs(self.mu) * self.rho * n)
        # per δ: s_δ with e^{−μ s_δ} h₀ = δ ĥ;  F_δ = d(s_δ) F₀ d(−s_δ), L_δ likewise
        # (proof of Lemma lem:hom_z)
        self.s_delta = -np.log(deltas * hhat / base.h) / self.mu
        E = np.exp(np.multiply.outer(self.s_delta, self.lam))  # (D, n) e^{λ s_δ}
        Fc0 = Vinv @ base.Fh @ V
        self.Fc = Fc0[None] * E[:, :, None] / E[:, None, :]  # (D, n, n)
        # L₀ = b₀ w₀ᵀ with b₀ = B_{h₀}, w₀ = e_nᵀ W_{h₀}⁻¹ (rank one)
        b0, w0 = base.Bh[:, 0], base.wn
        self.bc = (Vinv @ b0)[None] * E  # (D, n)
        self.wc = (w0 @ V)[None] / E  # (D, n)
        self.lndelta = np.log(deltas)[:, None]  # ln(|μ|ρ τ_δ) with τ_δ = nδĥ
        # rotation expm(Ãφ), in eigen-coordinates: real block form when Ã is X-skew
        self.real_rot = False
        if flow.exact_rotation:
            rot = _real_rotation(design)
            if rot is not None:
                left, right, self.blocks = rot
                self.left, self.right = Vinv @ left, right @ V
                self.real_rot = True
        if not self.real_rot:
            self.om = np.asarray(flow.om)
            self.left = Vinv @ flow.left
            self.right = flow.right @ V
        self.alpha, self.beta = dil.alpha, dil.beta
        hw = np.linalg.eigvalsh(H)
        self.lnp_lo = 0.5 * math.log(hw[0])  # m²·λ_min(H) ≤ cᵀHc ≤ m²·n·λ_max(H)
        self.lnp_hi = 0.5 * math.log(n * hw[-1])
        # unit P-norm state used as a placeholder for states outside the fast path
        e = np.zeros(n)
        e[0] = 1.0
        e /= math.sqrt(e @ dil.P @ e)
        self.placeholder = Vinv @ e
        # cancellation factor of the direct formula F_δ y + L_δ Q y, per δ row
        Fd = np.einsum("ij,djk,kl->dil", V, self.Fc, Vinv)
        Ld = np.einsum("di,dj->dij", self.bc @ V.T, self.wc @ Vinv)
        self.kappa_direct = _opnorms(dil, Fd) + _opnorms(dil, Ld)
        self._setup_quadrature(design, deltas * hhat, hhat)

    # -- the cancellation-free form of ũ_h for small steps
    def _setup_quadrature(self, design, steps: np.ndarray, hhat: float):
        """ũ_h(y) = e_nᵀW_h⁻¹(Q_{nh}(r) − A_hⁿ)y is, by variation of constants and the
        identities d_*(−ln h)e^{τA} = e^{(τ/h)A}d_*(−ln h), d_*(−ln h)B = B/h of Lemma
        lem:main (W_h = d_*(ln h)W_1),

            ũ_h(y) = ∫_0^n g(σ) u(x(hσ)) dσ,   g(σ) = e_nᵀ W_1⁻¹ e^{(n−σ)A} B,

        with u(x(t)) = r(t)^{1+μ} K e^{Ãŝ(t)} p along the exact closed loop from y
        (Corollary cor:hom_solution: r(t) = e^{ln r − ρŝ(t)} = ‖x(t)‖_d, p = d(−ln r)y and
        d(−ln r(t))x(t) = e^{Ãŝ(t)}p; K0 = 0 under Assumption 1). Gauss–Legendre on [0, n]
        is accurate to rounding when the step is small relative to the state,
        δ_eff = δ‖y‖_d^μ ≤ QUAD_DELTA_MAX (the integrand is analytic, its nearest
        singularity at σ = n/δ_eff), exactly where the direct formula loses
        ≈ log10 κ(δ) ~ (n−1)·log10(1/δ) digits. Used on the rows where eps·κ(δ) >
        QUAD_SWITCH; the state update there is y + (A_h − I)y + B_h ũ, with
        A_h − I = A·hφ₁(hA), B_h = hφ₁(hA)B (no cancellation)."""
        from numpy.polynomial.legendre import leggauss
        from scipy.linalg import expm

        from .sampling import controllability_Wh, zoh

        n, V, Vinv = self.n, self.V, self.Vinv
        D = steps.size
        A = np.asarray(design.A, dtype=float)
        b = np.asarray(design.B, dtype=float)[:, 0]
        eps = np.finfo(float).eps
        K0_ok = float(np.linalg.norm(design.K0)) <= 1e-13 * (1.0 + np.linalg.norm(design.K))
        omax = float(np.max(np.abs(self.om))) if not self.real_rot else max(
            [abs(o) for _, _, o in self.blocks], default=0.0)
        # total rotation phase over the interval ≈ ω_max·nh_eff = ω_max·δ_eff/(|μ|ρ) ≤ 2
        self.delta_q_max = QUAD_DELTA_MAX
        if omax > 0:
            self.delta_q_max = min(QUAD_DELTA_MAX, 2.0 * abs(self.mu) * self.rho / omax)
        deltas = steps / hhat
        self.quad = (eps * self.kappa_direct > QUAD_SWITCH) & (deltas <= self.delta_q_max)
        if not K0_ok:
            self.quad[:] = False
        self.Eq = np.zeros((D, n, n))  # eigen-coordinates of A_h − I
        self.bq = np.zeros((D, n))  # eigen-coordinates of B_h
        if not np.any(self.quad):
            return
        # nodes: Gauss–Legendre error ~ max(ϱ^{−2q}, (φ/4)^{2q}/(2q)!) with ϱ ≈ 4/δ_q the
        # Bernstein ellipse through the singularity σ = n/δ_q and φ the rotation phase over
        # the interval; δ_q = twice the largest quadrature δ (states drifting beyond it
        # use the direct formula, accurate there)
        self.delta_q = min(self.delta_q_max, 2.0 * float(np.max(deltas[self.quad])))
        phase = omax * self.delta_q / (abs(self.mu) * self.rho)
        q = max(4, (n + 1) // 2 + 2)
        while q < QUAD_NODES_MAX and max(
            (4.0 / self.delta_q) ** (-2 * q),
            (phase / 4.0) ** (2 * q) / math.factorial(2 * q),
        ) > 1e-18:
            q += 1
        self.quad_nodes = q
        x, w = leggauss(q)
        self.qsig = 0.5 * n * (x + 1.0)  # nodes on [0, n]
        A1, B1 = zoh(A, b[:, None], 1.0)
        W1 = controllability_Wh(A1, B1)
        en_W1inv = np.linalg.solve(W1.T, np.eye(n)[-1])
        g = np.array([en_W1inv @ expm((n - sj) * A) @ b for sj in self.qsig])
        self.qG = 0.5 * n * w * g  # weights of ∫_0^n g(σ)·(·) dσ
        self.kl = (np.asarray(design.K, dtype=float)[0] @ V) @ self.left  # K V · left
        rows = np.flatnonzero(self.quad)
        hs = steps[rows]
        # h φ₁(hA) = Σ_k h^{k+1} A^k/(k+1)! (a finite sum for nilpotent A; the series is
        # exact for any A and converges fast for the small h of these rows)
        nA = float(np.linalg.norm(A, 2))
        hphi = np.zeros((rows.size, n, n))
        Ak = np.eye(n)
        coef = hs.copy()
        for k in range(200):
            hphi += coef[:, None, None] * Ak[None]
            Ak = Ak @ A
            coef = coef * hs / (k + 2)
            if float(np.max(coef)) * nA ** (k + 1) <= 1e-18 * float(np.min(hs)):
                break
        self.Eq[rows] = np.einsum("ij,jk,dkl,lm->dim", Vinv, A, hphi, V)
        self.bq[rows] = np.einsum("ij,djk,k->di", Vinv, hphi, b)

    def _u_quad(self, s, t, lndelta):
        """ũ for states with s = ln‖y‖_d, t = right·z (z = d(−s)y, eigen-coordinates)."""
        mu, rho, n = self.mu, self.rho, self.n
        sg = 1.0 if mu > 0 else -1.0
        with np.errstate(over="ignore", invalid="ignore", under="ignore", divide="ignore"):
            deff = np.exp(mu * s + lndelta)  # δ_eff = δ r^μ
            base = np.exp((1.0 + mu) * s)
            if self.real_rot:
                kl = self.kl
                single = [i for i in range(n)
                          if all(i not in (a, c) for a, c, _ in self.blocks)]
                gam = sum((kl[i] * t[i] for i in single), 0.0)
                ab = [(kl[a] * t[a] + kl[c] * t[c], kl[a] * t[c] - kl[c] * t[a], om)
                      for a, c, om in self.blocks]
            else:
                at = [self.kl[i] * t[i] for i in range(n)]
            u = 0.0
            for sj, Gj in zip(self.qsig, self.qG, strict=True):
                lg = np.log1p(sg * deff * (sj / n))
                sh = lg / (rho * mu)
                wgt = Gj * base * np.exp(-(1.0 + mu) / mu * lg)
                if self.real_rot:
                    val = gam
                    for al, be, om in ab:
                        val = val + np.cos(om * sh) * al + np.sin(om * sh) * be
                else:
                    val = sum((at[i] * np.exp(-1j * self.om[i] * sh) for i in range(n)), 0.0)
                    val = val.real
                u = u + wgt * val
        return u, deff

    def M1_minus_I(self, flow: Flow, deltas: np.ndarray, hhat: float) -> np.ndarray:
        """E(δ) = M_{δĥ}(1) − I per δ row (original coordinates): the direct formula on the
        direct rows, the quadrature one (no cancellation) on the others."""
        n, V, Vinv = self.n, self.V, self.Vinv
        Fd = np.einsum("ij,djk,kl->dil", V, self.Fc, Vinv)
        bd = self.bc @ V.T
        wd = self.wc @ Vinv
        Q1 = np.stack([flow.Q(n * d * hhat, 1.0) for d in deltas])
        E = Fd + np.einsum("di,dj,djk->dik", bd, wd, Q1) - np.eye(n)[None]
        rows = np.flatnonzero(self.quad)
        if rows.size:
            # K̃_h(1) in eigen-coordinates (u = K̃ z for y = V z, argument r = 1: s = 0)
            zero = np.zeros((rows.size, 1))
            lnd = np.log(deltas[rows])[:, None]
            Kt = np.stack([
                self._u_quad(zero, [zero + self.right[a, i] for a in range(n)], lnd)[0][:, 0]
                for i in range(n)
            ], axis=1)  # (Dq, n)
            Ec = self.Eq[rows] + np.einsum("di,dj->dij", self.bq[rows], Kt)
            E[rows] = np.einsum("ij,djk,kl->dil", V, Ec, Vinv)
        return E

    # -- ‖y‖_d: safeguarded Newton on ln f(s), f(s) = ‖d(−s)y‖² (as Dilation.lognorm)
    def _fg(self, Z):
        f = g = 0.0
        for i, j, hij, hpij in self.pairs:
            zz = Z[i] * Z[j]
            f = f + hij * zz
            g = g + hpij * zz
        return f, g

    def _newton(self, C, lm, s, maxiter: int, tol: float, compact_below: float = 0.05):
        """Newton iterations for the state e^{lm}·C from the guess s (finite, same shape
        as the C[i]).

        Returns (s, converged). Arrays may be of any shape; once fewer than
        ``compact_below`` of the entries are still moving, the rest continue on a
        compacted copy."""
        lam = self.lam
        lo = np.full(s.shape, -np.inf)
        hi = np.full(s.shape, np.inf)
        done = np.zeros(s.shape, dtype=bool)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for it in range(maxiter):
                Z = [C[i] * np.exp(lm - lam[i] * s) for i in range(self.n)]
                f, g = self._fg(Z)
                lf = np.log(f)
                lo = np.where(lf > 0, s, lo)
                hi = np.where(lf < 0, s, hi)
                s_new = s + lf * f / g
                out = ~((s_new >= lo) & (s_new <= hi))
                # a Newton step below NEWTON_ACCEPT is final: the next error is ≤
                # (α²/β)·step² (quadratic convergence of Newton on ln f), below rounding
                step = np.abs(s_new - s)
                done = step <= NEWTON_ACCEPT * (1.0 + np.abs(s))
                if np.any(out):
                    s_new = np.where(out, 0.5 * (lo + hi), s_new)
                    done &= ~out
                    done |= np.abs(s_new - s) <= tol * (1.0 + np.abs(s))
                s = s_new
                nleft = s.size - int(np.count_nonzero(done))
                if nleft == 0:
                    break
                if nleft < compact_below * s.size:
                    # finish the few stragglers on a compacted copy
                    shape = s.shape
                    idx = np.flatnonzero(~done)
                    sub_s, sub_ok = self._newton(
                        [c.reshape(-1)[idx] for c in C], lm.reshape(-1)[idx], s.reshape(-1)[idx],
                        maxiter - it - 1, tol, compact_below=0.0,
                    )
                    s, done = s.reshape(-1).copy(), done.reshape(-1).copy()
                    s[idx], done[idx] = sub_s, sub_ok
                    s, done = s.reshape(shape), done.reshape(shape)
                    break
        return s, done & np.isfinite(s)

    def lognorm(self, C, s_guess, active, maxiter: int = 40, tol: float = 1e-13):
        """s = ln‖y‖_d and Z = d(−s)y (eigen-coordinates) of every active state.

        Returns (s, Z, zero, bad): zero = the state is the origin (or below e^{−650};
        s = −inf, Z = 0), bad = not finite or above e^{650} (diverged). Newton runs on
        the state scaled by m = max|c_i| (z_i = (c_i/m)·e^{ln m − λ_i s}); states where it
        does not converge go through :meth:`Dilation.lognorm` (bisection-safeguarded)."""
        n = self.n
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.abs(C[0])
            for i in range(1, n):
                m = np.maximum(m, np.abs(C[i]))
            lm = np.log(m)
            bad = active & ~(lm <= _LOG_HUGE)  # also NaN
            zero = active & ~bad & (lm < _LOG_ZERO)
            live = active & ~bad & ~zero
        all_live = bool(np.all(live))
        if all_live:
            Cs = [c / m for c in C]
        else:
            m1 = np.where(live, m, 1.0)
            lm = np.where(live, lm, 0.0)
            Cs = [np.where(live, C[i] / m1, self.placeholder[i]) for i in range(n)]
        # crude bracket of the root from ln m (‖y‖² = cᵀHc ∈ [h_lo, h_hi]·m²)
        lp_lo, lp_hi = lm + self.lnp_lo, lm + self.lnp_hi
        lo = np.minimum(np.minimum(lp_lo / self.alpha, lp_lo / self.beta),
                        np.minimum(lp_hi / self.alpha, lp_hi / self.beta))
        hi = np.maximum(np.maximum(lp_lo / self.alpha, lp_lo / self.beta),
                        np.maximum(lp_hi / self.alpha, lp_hi / self.beta))
        s0 = np.where(np.isfinite(s_guess), s_guess, 0.5 * (lo + hi))
        s0 = np.minimum(np.maximum(s0, lo), hi)
        s, ok = self._newton(Cs, lm, s0, maxiter, tol)
        slow = live & ~ok
        s = s if all_live else np.where(live, s, -np.inf)
        if np.any(slow):
            idx = np.nonzero(slow)
            Yslow = np.stack([C[i][idx] for i in range(n)], axis=1) @ self.V.T
            s[idx] = self.dil.lognorm(Yslow)
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            Z = [Cs[i] * np.exp(lm - self.lam[i] * s) for i in range(n)]
            if not all_live:
                Z = [np.where(live, z, 0.0) for z in Z]
        return s, Z, zero, bad

    def chunk(self, sl: slice) -> _Kernel:
        """A view of the kernel restricted to the δ rows ``sl``."""
        k = copy.copy(self)
        k.Fc, k.bc, k.wc, k.lndelta = self.Fc[sl], self.bc[sl], self.wc[sl], self.lndelta[sl]
        k.quad, k.Eq, k.bq = self.quad[sl], self.Eq[sl], self.bq[sl]
        return k

    # -- u = w_δ · Q_{nδĥ}(‖y‖_d) y, from s = ln‖y‖_d and Z = d(−s)y (cor:hom_solution)
    def control(self, s, Z, live):
        mu, rho, n = self.mu, self.rho, self.n
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            a = mu * s + self.lndelta  # ln(|μ|ρτ r^μ)
            if mu > 0:
                alive = live
                lg = np.logaddexp(0.0, a)
            else:
                alive = live & (a < 0)
                lg = np.log(-np.expm1(np.minimum(a, -1e-300)))
            sh = np.where(alive, lg / (rho * mu), 0.0)
            sigma = np.where(alive, s - rho * sh, 0.0)
            # t = right · z, rotated, r = left · t  (expm(Ãŝ) z)
            t = [sum(self.right[i, j] * Z[j] for j in range(n)) for i in range(n)]
            if self.real_rot:
                for i, j, om in self.blocks:
                    c, sn = np.cos(om * sh), np.sin(om * sh)
                    t[i], t[j] = c * t[i] + sn * t[j], c * t[j] - sn * t[i]
            else:
                t = [t[i] * np.exp(-1j * self.om[i] * sh) for i in range(n)]
            # u = Σ_i w_i e^{λ_i σ} r_i
            u = 0.0
            for i in range(n):
                ri = sum(self.left[i, j] * t[j] for j in range(n))
                if not self.real_rot:
                    ri = ri.real
                u = u + (self.wc[:, i : i + 1] * np.exp(self.lam[i] * sigma)) * ri
        return np.where(alive, u, 0.0)

    def advance(self, C, s, Z, live):
        """One step y ← M_{δĥ}(‖y‖_d) y of every live state (eigen-coordinates): the direct
        formula F_δ y + b_δ (w_δ·Q y), or on the quadrature rows (while δ_eff ≤
        delta_q) y + (A_h − I)y + B_h ũ."""
        n = self.n
        use_q = None
        if np.any(self.quad):
            with np.errstate(over="ignore", invalid="ignore"):
                deff = np.exp(self.mu * s + self.lndelta)
            use_q = self.quad[:, None] & live & (deff <= self.delta_q)
        all_q = use_q is not None and bool(np.all(use_q | ~live))
        out_d = None
        if not all_q:
            with np.errstate(over="ignore", invalid="ignore"):
                out_d = self.step(C, self.control(s, Z, live))
            if use_q is None or not np.any(use_q):
                return out_d
        t = [sum(self.right[i, j] * Z[j] for j in range(n)) for i in range(n)]
        uq, _ = self._u_quad(s, t, self.lndelta)
        uq = np.where(use_q, uq, 0.0)
        out_q = []
        for i in range(n):
            acc = C[i] + self.bq[:, i : i + 1] * uq
            for j in range(n):
                acc = acc + self.Eq[:, i, j : j + 1] * C[j]
            out_q.append(acc)
        if out_d is None:
            return out_q
        return [np.where(use_q, out_q[i], out_d[i]) for i in range(n)]

    def step(self, C, u):
        """c ← F_δ c + b_δ u."""
        n = self.n
        out = []
        for i in range(n):
            acc = self.bc[:, i : i + 1] * u
            for j in range(n):
                acc = acc + self.Fc[:, i, j : j + 1] * C[j]
            out.append(acc)
        return out


def _trajectories(ker: _Kernel, c0: np.ndarray, cw: np.ndarray | None, k_max: int,
                  keep_all: bool = False):
    """Iterate Θ_k for the δ rows of ``ker``: samples c0 (N, n) for every row plus one
    extra sample per row cw (D, n) (if given). Returns (worst (k_max, D), diverged
    (k_max, D)), and with ``keep_all`` every value (k_max, D, N[+1]) as a third item."""
    n = ker.n
    D = ker.Fc.shape[0]
    if cw is None:
        N = c0.shape[0]
        C = [np.ascontiguousarray(np.broadcast_to(c0[:, i], (D, N))) for i in range(n)]
    else:
        N = c0.shape[0] + 1
        C = [np.concatenate([np.broadcast_to(c0[:, i], (D, N - 1)), cw[:, i : i + 1]], axis=1)
             for i in range(n)]
    allv = np.zeros((k_max, D, N)) if keep_all else None
    dead = np.zeros((D, N), dtype=bool)  # reached the origin
    div = np.zeros((D, N), dtype=bool)  # diverged (left the float range / NaN)
    worst = np.zeros((k_max, D))
    ndiv = np.zeros((k_max, D), dtype=int)
    s, Z, zero, bad = ker.lognorm(C, np.zeros((D, N)), np.ones((D, N), dtype=bool))
    s_prev = s
    for k in range(1, k_max + 1):
        dead |= zero
        div |= bad
        live = ~(dead | div)
        C = ker.advance(C, s, Z, live)
        if not np.all(live):
            C = [np.where(live, c, 0.0) for c in C]
        with np.errstate(invalid="ignore"):
            guess = 2.0 * s - s_prev  # linear extrapolation of ln‖y_k‖_d
        s_prev = s
        s, Z, zero, bad = ker.lognorm(C, guess, live)
        dead |= zero
        div |= bad
        with np.errstate(over="ignore"):
            val = np.exp(np.minimum(s, 700.0))
        val = np.where(dead, 0.0, val)
        val = np.where(div | np.isnan(val), np.inf, val)
        worst[k - 1] = np.max(val, axis=1)
        ndiv[k - 1] = np.sum(div, axis=1)
        if keep_all:
            allv[k - 1] = val
    return (worst, ndiv, allv) if keep_all else (worst, ndiv)


def theta_norms(design, deltas, samples, k_max: int, h: float | None = None) -> np.ndarray:
    """‖Θ_k(δ, v)v‖_d for k = 1..k_max, every δ in ``deltas`` (units of ĥ) and every
    sample v (rows of ``samples``, unit P-norm): array (k_max, len(deltas), len(samples)).
    0 where the trajectory reached the origin, +inf where it diverged. Same kernel as
    :func:`certify_design` (base step ``h``, default ĥ)."""
    check_assumptions(design)
    deltas = np.atleast_1d(np.asarray(deltas, dtype=float))
    hhat = 1.0 / (abs(design.mu) * design.rho * design.n)
    flow = Flow(design)
    base = Sampler(design, hhat if h is None else float(h), flow=flow)
    ker = _Kernel(design, flow, base, deltas)
    c0 = np.asarray(samples, dtype=float) @ ker.Vinv.T
    return _trajectories(ker, c0, None, int(k_max), keep_all=True)[2]


def _real_rotation(design):
    """expm(Ãφ) = left · R(φ) · right with R(φ) real block-diagonal rotations
    (Ã X-skew: S = X^{−1/2}ÃX^{1/2} skew, real Schur S = U T Uᵀ). Returns
    (left, right, blocks [(i, i+1, ω)]) or None if T is not in the expected form."""
    from scipy.linalg import schur

    from .linalg import spd_sqrt

    Xh, Xmh = spd_sqrt(design.X)
    S = Xmh @ design.Atilde @ Xh
    Sk = 0.5 * (S - S.T)
    T, U = schur(Sk, output="real")
    n = T.shape[0]
    scale = max(np.abs(T).max(), 1e-300)
    blocks = []
    i = 0
    while i < n:
        if i + 1 < n and abs(T[i + 1, i]) > 1e-12 * scale:
            b = T[i, i + 1]
            diag = abs(T[i, i]) + abs(T[i + 1, i + 1])
            if abs(T[i + 1, i] + b) > 1e-9 * scale or diag > 1e-9 * scale:
                return None
            # expm([[0, b], [−b, 0]]φ) = [[cos bφ, sin bφ], [−sin bφ, cos bφ]]
            blocks.append((i, i + 1, float(b)))
            i += 2
        else:
            if abs(T[i, i]) > 1e-9 * scale:
                return None
            i += 1
    return Xh @ U, U.T @ Xmh, blocks


# ----------------------------------------------------------------------------- main


def certify_design(
    design,
    h: float | None = None,
    delta_points: int = 200,
    sphere_points: int = 2000,
    k_max: int = 10,
    seed: int = 0,
    delta_min_fraction: float = 1e-3,
    progress: Callable[[int, int], None] | None = None,
) -> Certificate:
    """Numerical certificate of Theorem thm:consistency for one Assumption-1 design.

    ``h``: the base step h₀ of the computation (default ĥ). By Lemma lem:hom_z the result
    does not depend on it (tests check this); all δ values are reported in units of ĥ.
    ``progress(done, total)`` is called after each chunk of δ rows of the trajectories.
    Raises :class:`AssumptionError` outside Assumption 1, HomdiscError for bad arguments.
    """
    import time

    t0 = time.perf_counter()
    check_assumptions(design)
    for name, val, lo in (("delta_points", delta_points, 2), ("sphere_points", sphere_points, 1),
                          ("k_max", k_max, 1)):
        if int(val) != val or val < lo:
            raise HomdiscError(f"certify: {name} must be an integer >= {lo} (got {val})")
    delta_points, sphere_points, k_max = int(delta_points), int(sphere_points), int(k_max)
    n, mu, rho = design.n, float(design.mu), float(design.rho)
    dil = design.dil
    hhat = 1.0 / (abs(mu) * rho * n)
    h0 = hhat if h is None else float(h)
    if not (h0 > 0 and math.isfinite(h0)):
        raise HomdiscError(f"certify: h must be a positive number (got {h})")
    flow = Flow(design)
    base = Sampler(design, h0, flow=flow)
    F0, L0 = base.Fh, base.Lh
    rho0 = (hhat / h0) ** (1.0 / mu)  # local radius at h₀: (ĥ/h₀)^{1/μ}

    # ---- radius and r*
    if mu < 0:
        r_lm = lower_minus_radius(F0, dil, rho0) / rho0
        radius = Radius(
            "r_lower_minus",
            r_lm,
            False,
            "r̲⁻ of Lemma lem:hom_con_discr: sup{r ∈ (0,1] : max_{i=1..n} "
            "‖F_ĥ^{i−1} d(ln r)‖ ≤ 1} (P-induced norms), by bisection on ln r; "
            "r* = (r̲⁻)^μ",
        )
        r_star = r_lm**mu
    else:
        r_up = upper_plus_radius(F0, L0, dil, rho0) / rho0
        radius = Radius(
            "r_upper_plus_bound",
            r_up,
            True,
            "a bound, not the exact r̄⁺: (1 + 1e-6) × the smallest r with "
            "Σ_{i=1..n} ‖d(−ln r) F_ĥ^{i−1} L_ĥ‖ ≤ 1 (triangle inequality; exceeds "
            "max_{‖v_i‖≤1} ‖Σ F_ĥ^{i−1} L_ĥ v_i‖_d); r* = (r̄⁺)^μ",
        )
        r_star = r_up**mu
    deltas = delta_grid(r_star, delta_points, delta_min_fraction)
    t_radius = time.perf_counter()

    # ---- k* = 1: Δ(δ) = P − M_δ(1)ᵀ P M_δ(1) = −(EᵀP + PE + EᵀPE), E = M_δ(1) − I
    ker = _Kernel(design, flow, base, deltas)
    Vinvm = ker.Vinv
    E1 = ker.M1_minus_I(flow, deltas, hhat)
    P = dil.P
    PE = np.einsum("ij,djk->dik", P, E1)
    Delta = -(PE + np.transpose(PE, (0, 2, 1)) + np.einsum("dji,djk->dik", E1, PE))
    Delta = 0.5 * (Delta + np.transpose(Delta, (0, 2, 1)))
    lam_min = np.linalg.eigvalsh(Delta)[:, 0]
    M1 = E1 + np.eye(n)[None]
    T = np.einsum("ij,djk,kl->dil", dil.Ph, M1, dil.Pmh)
    _U, sig, Wt = np.linalg.svd(T)
    M_norm = sig[:, 0]
    kappa = np.where(ker.quad, 1.0 + _opnorms(dil, E1), ker.kappa_direct)
    v_worst = np.einsum("ij,dj->di", dil.Pmh, Wt[:, 0, :])  # unit P-norm, ‖M v‖ = ‖M‖
    t_k1 = time.perf_counter()

    # ---- k ≥ 1: trajectories Θ_k(δ, v)v, the same sphere samples for every δ plus the
    # worst k = 1 direction of each δ; in chunks of δ rows (cache-sized arrays)
    V0 = sphere_samples(P, sphere_points, seed)  # (N, n)
    N = sphere_points + 1
    c0 = V0 @ Vinvm.T  # (N, n) eigen-coordinates
    cw = v_worst @ Vinvm.T  # (D, n)
    worst = np.zeros((k_max, delta_points))
    ndiv = np.zeros((k_max, delta_points), dtype=int)
    rows = max(1, _CHUNK_STATES // N)
    starts = list(range(0, delta_points, rows))
    for ci, a in enumerate(starts):
        sl = slice(a, min(a + rows, delta_points))
        w, nd = _trajectories(ker.chunk(sl), c0, cw[sl], k_max)
        worst[:, sl], ndiv[:, sl] = w, nd
        if progress is not None:
            progress(ci + 1, len(starts))
    t_end = time.perf_counter()
    return Certificate(
        n=n,
        mu=mu,
        rho=rho,
        hhat=hhat,
        base_step=h0,
        r_star=float(r_star),
        radius=radius,
        F_nilpotency_residual=float(base.F_nilpotency_residual),
        deltas=deltas,
        lambda_min=lam_min,
        M_norm=M_norm,
        kappa=kappa,
        worst=worst,
        diverged=ndiv,
        delta_points=delta_points,
        sphere_points=sphere_points,
        k_max=k_max,
        seed=int(seed),
        delta_min_fraction=float(delta_min_fraction),
        timings={
            "radius_s": t_radius - t0,
            "k1_s": t_k1 - t_radius,
            "trajectories_s": t_end - t_k1,
            "total_s": t_end - t0,
        },
    )
