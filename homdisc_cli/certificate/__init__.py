"""Numerical certificate of Theorem 5 (consistency of the discretization). No I/O.

What is computed, for a design under Assumption 1 (single input, A nilpotent, (A, B)
controllable, μ ≠ 0), at the base step h₀ (ĥ = 1/(|μ|ρn), the paper's base step, by default):

1. F_{h₀}, L_{h₀} (the closed-loop matrices of the consistent scheme) and the
   nilpotency residual ‖F_{h₀}^n‖ (P-norm).
2. The radius of Lemma 2 and r* of Theorem 5:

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
3. The k* = 1 test of Remark 3 (with its misprint fixed):
   Δ(δ) = P − M_{δĥ}(1)ᵀ P M_{δĥ}(1) on a geometric grid of [f·r*, r*]; k* = 1 holds
   on the grid iff λ_min(Δ(δ)) > 0 at every grid point (λ_min → 0 as δ → 0 is
   expected: M_{δĥ}(1) → I).
4. The k* > 1 test: Θ_k(δ, v)v of the consistency condition is the closed-loop consistent trajectory
   y_0 = v, y_{k+1} = M_{δĥ}(‖y_k‖_d) y_k (Lemma 3). It is iterated for
   k = 1..k_max from seeded, P-normalized sphere samples (the same for every δ) plus,
   for each δ, the unit vector that maximizes ‖M_{δĥ}(1)v‖ (the worst k = 1 direction),
   for all samples and all δ at once; per k the worst ‖Θ_k v‖_d overall and per δ.
   The smallest k with every value < 1 is the k* found (k = 1 also needs the exact
   λ_min test); ``worst`` is its largest value ‖Θ_k* v‖_d.
5. Refinement off the grid (:mod:`.refine`): local maximization over (δ, v) from the
   worst grid points of k* (``kstar.refined``); the verdict uses the refined value.
   The normalized ``margin`` has a positive limit as δ → 0 when k* works: k* = 1:
   min λ_min(Δ(δ))/δ, k* > 1: min (1 − ‖Θ_k* v‖_d)/δ.

A verdict from a grid is evidence, not a proof: the wording is "holds on the grid".

Layout: :mod:`.result` (Certificate, Radius), :mod:`.radii` (r̲⁻, r̄⁺), :mod:`.kernel`
(the vectorized trajectory kernel), :mod:`.driver` (certify_design and the grids).
"""

from __future__ import annotations

from .driver import (
    DEFAULTS,
    AssumptionError,
    certify_design,
    check_assumptions,
    delta_grid,
    sphere_samples,
    theta_norms,
)
from .radii import lower_minus_radius, upper_plus_radius
from .result import Certificate, Radius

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
