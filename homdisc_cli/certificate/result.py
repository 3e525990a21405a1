"""The result objects of a certificate: :class:`Radius` and :class:`Certificate`. No I/O."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Radius", "Certificate", "ROUNDING_SAFETY", "first_k"]

#: safety factor of the rounding estimate of ‖Θ_k v‖_d (see Certificate.rounding)
ROUNDING_SAFETY = 16.0


def first_k(k_ok: Callable[[int], bool], k_max: int) -> int | None:
    """The smallest k in 1..k_max with ``k_ok(k)`` (None: none), the k* rule of every
    certificate class.

    Parameters
    ----------
    k_ok : callable
        Whether the condition holds at step k.
    k_max : int
        Largest k tried.

    Returns
    -------
    int or None
    """
    return next((k for k in range(1, k_max + 1) if k_ok(k)), None)


@dataclass
class Radius:
    """The radius of Lemma 2 that defines r*.

    Parameters
    ----------
    name : str
        ``r_lower_minus`` or ``r_upper_plus_bound``.
    value : float
        The radius (ĥ convention).
    is_bound : bool
        True for the bound r̄⁺ (not the exact value).
    description : str
        What was computed, in words.
    """

    name: str  # "r_lower_minus" | "r_upper_plus_bound"
    value: float
    is_bound: bool
    description: str

    def to_dict(self) -> dict:
        """Return the JSON form.

        Returns
        -------
        dict
            The JSON form.
        """
        return {
            "name": self.name,
            "value": self.value,
            "is_bound": self.is_bound,
            "description": self.description,
        }


@dataclass
class Certificate:
    """Everything :func:`certify_design` computed; ``to_dict()`` gives the certificate.json
    keys.

    δ values are in units of ĥ (the sampling step is δĥ), whatever the base step.

    Parameters
    ----------
    n : int
        Dimension.
    mu : float
        Homogeneity degree μ.
    rho : float
        ρ of the design.
    hhat : float
        ĥ = 1/(|μ|ρn).
    base_step : float
        The step h₀ the computation used.
    r_star : float
        r* of Theorem 5.
    radius : Radius
        The radius that defines r*.
    F_nilpotency_residual : float
        ‖F_{h₀}ⁿ‖ (P-norm).
    deltas : ndarray
        (N_δ,) the δ grid.
    lambda_min : ndarray
        (N_δ,) λ_min(Δ(δ)) of the k* = 1 test.
    M_norm : ndarray
        (N_δ,) ‖M_{δĥ}(1)‖ (P-induced).
    kappa : ndarray
        (N_δ,) the cancellation factor ‖F_{δĥ}‖ + ‖L_{δĥ}‖.
    worst : ndarray
        (k_max, N_δ) max over samples of ‖Θ_k(δ, v)v‖_d.
    diverged : ndarray
        (k_max, N_δ) number of diverged samples.
    delta_points : int
        Size of the δ grid.
    sphere_points : int
        Number of sphere samples.
    k_max : int
        Largest k searched.
    seed : int
        Seed of the samples.
    delta_min_fraction : float
        Smallest δ as a fraction of r*.
    radius_at_h : dict, optional
        See :meth:`set_sampling_period`.
    extra_points_per_delta : int
        Sample points added per δ (the worst k = 1 direction).
    timings : dict
        Seconds per stage.
    refined : dict
        k -> {k, worst, delta, v}: the largest ‖Θ_k(δ, v)v‖_d found by local maximization
        off the grid from its worst points (:mod:`homdisc_cli.certificate.refine`); the
        verdict uses it for the k it contains.
    refine_evaluations : int
        Trajectories evaluated by the refinement.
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
    refined: dict = field(default_factory=dict)
    refine_evaluations: int = 0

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
        grow like δ^{−(n−1)} while M_{δĥ} → I).

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        ndarray
            (N_δ,).
        """
        return ROUNDING_SAFETY * k * np.finfo(float).eps * self.kappa

    def unresolved(self, k: int) -> np.ndarray:
        """Grid points where max ‖Θ_k v‖_d < 1 but by less than the rounding estimate.

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        ndarray
            (N_δ,) bool.
        """
        w = self.worst[k - 1]
        return (w < 1.0) & (w >= 1.0 - self.rounding(k))

    def k_ok_grid(self, k: int) -> bool:
        """Every grid value ‖Θ_k v‖_d < 1 by more than its rounding estimate (k = 1 also
        needs λ_min(Δ) > 0).

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        bool
        """
        ok = bool(np.all(self.worst[k - 1] < 1.0 - self.rounding(k)))
        return ok and (self.k1_holds if k == 1 else True)

    def rounding_at(self, k: int, delta: float) -> float:
        """The rounding estimate of ‖Θ_k v‖_d at an off-grid δ (κ interpolated in ln δ).

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.
        delta : float
            δ (units of ĥ) inside the grid's range.

        Returns
        -------
        float
        """
        kap = float(np.interp(math.log(delta), np.log(self.deltas), self.kappa))
        return ROUNDING_SAFETY * k * float(np.finfo(float).eps) * kap

    def k_ok(self, k: int) -> bool:
        """:meth:`k_ok_grid` and, when the refinement ran for k, its refined worst value
        is < 1 by more than the rounding estimate at its δ.

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        bool
        """
        if not self.k_ok_grid(k):
            return False
        r = self.refined.get(k)
        if r is None:
            return True
        return bool(r["worst"] < 1.0 - self.rounding_at(k, r["delta"]))

    @property
    def kstar(self) -> int | None:
        return first_k(self.k_ok, self.k_max)

    def worst_of(self, k: int) -> float:
        """max ‖Θ_k(δ, v)v‖_d over the grid and the refinement.

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        float
        """
        w = float(self.per_k_worst[k - 1])
        r = self.refined.get(k)
        return max(w, float(r["worst"])) if r is not None else w

    def margin_of(self, k: int) -> float:
        """The normalized margin of k, with a positive limit as δ → 0 when k works:
        k = 1: min over the grid of λ_min(Δ(δ))/δ; k > 1: min over the grid and the
        refined point of (1 − ‖Θ_k(δ, v)v‖_d)/δ.

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        float
        """
        if k == 1:
            return float(np.min(self.lambda_min / self.deltas))
        with np.errstate(invalid="ignore", over="ignore"):
            m = float(np.min((1.0 - self.worst[k - 1]) / self.deltas))
        r = self.refined.get(k)
        if r is not None:
            m = min(m, (1.0 - float(r["worst"])) / float(r["delta"]))
        return m

    @property
    def kstar_worst(self) -> float | None:
        """max ‖Θ_{k*}(δ, v)v‖_d (grid and refinement), None without k*."""
        k = self.kstar
        return None if k is None else self.worst_of(k)

    @property
    def margin(self) -> float | None:
        """The normalized margin of k* (:meth:`margin_of`), None without k*."""
        k = self.kstar
        return None if k is None else self.margin_of(k)

    @property
    def holds(self) -> bool:
        return self.kstar is not None

    def set_sampling_period(self, h: float) -> None:
        """Fill ``radius_at_h``: the radius of Lemma 2 for the sampling
        period h, r·(ĥ/h)^{1/μ} (Lemma 1).

        Parameters
        ----------
        h : float
            The sampling period of the spec.
        """
        h = float(h)
        self.radius_at_h = {
            "h": h,
            "value": self.radius.value * (self.hhat / h) ** (1.0 / self.mu),
            "meaning": (
                "‖x0‖_d ≤ value ⇒ x_k = 0 for all k ≥ n (Lemma 2, item 1)"
                if self.mu < 0
                else "‖x_k‖_d ≤ value for all k ≥ n, from any x0 (Lemma 2, "
                "item 3; from the bound r̄⁺)"
            ),
        }

    def decrease_ratio(self, k: int) -> np.ndarray:
        """(1 − max_v ‖Θ_k v‖_d) / (1 − ‖x(kδĥ)‖_d of the continuous loop) per δ: 1 when
        the sampled loop decreases the norm as fast as the continuous one, ≤ 0 where it
        does not decrease it at all.

        Parameters
        ----------
        k : int
            1 ≤ k ≤ k_max.

        Returns
        -------
        ndarray
            (N_δ,).
        """
        from ..core.homogeneity import continuous_reference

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
            if k > 1:
                kt = (f"k* = {k} (max ‖Θ_{k}(δ,v)v‖_d = {self.kstar_worst:.6g} < 1"
                      f"{self._refined_text(k)}; normalized margin min (1 − ‖Θ_{k} v‖_d)/δ = "
                      f"{self.margin:.3g})")
            else:
                kt = f"k* = 1 (max ‖Θ_1(δ,v)v‖_d = {self.kstar_worst:.6g} < 1)"
            return (
                f"The consistency condition of Theorem 5 holds on a grid of "
                f"{self.grid_text} with {kt}, "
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
        off = [f"k = {q}: {float(r['worst']):.6g} at δ = {float(r['delta']):.4g}"
               for q, r in sorted(self.refined.items()) if not self.k_ok(q)]
        rtext = ("; some k passes on the grid points but local maximization off the grid "
                 "finds ‖Θ_k(δ,v)v‖_d ≥ 1 (" + ", ".join(off) + ")") if off else ""
        return (
            f"The consistency condition of Theorem 5 does not hold on a grid of "
            f"{self.grid_text} for any k ≤ k_max = {self.k_max}, {rng}: for every k some "
            f"point has ‖Θ_k(δ,v)v‖_d ≥ 1 (smallest worst grid value "
            f"{self.per_k_worst[best - 1]:.6g} at k = {best}){dtext}{utext}{rtext}; {k1}. "
            "No k* was found up to k_max."
        )

    def _refined_text(self, k: int) -> str:
        r = self.refined.get(k)
        if r is None:
            return ""
        return (f", refined off the grid: {float(r['worst']):.6g} at δ = "
                f"{float(r['delta']):.4g}")

    def to_dict(self) -> dict:
        """Return the JSON form.

        Returns
        -------
        dict
            The certificate.json content (grid, k* = 1 test, k* search, verdict).
        """
        per_k = []
        for k in range(1, self.k_max + 1):
            ratio = self.decrease_ratio(k)
            j = int(np.nanargmin(np.where(np.isnan(ratio), np.inf, ratio)))
            per_k.append(
                {
                    "k": k,
                    "worst": _finite_or_none(self.worst_of(k)),
                    "worst_grid": _finite_or_none(self.per_k_worst[k - 1]),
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
                "worst": self.kstar_worst,
                "margin": self.margin,
                "refined": (self.refined.get(self.kstar) if self.kstar is not None
                            else (self.refined[max(self.refined)] if self.refined else None)),
                "refined_per_k": [self.refined[k] for k in sorted(self.refined)],
                "refine_evaluations": self.refine_evaluations,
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

