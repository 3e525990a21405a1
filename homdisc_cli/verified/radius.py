"""Proven radii of the local-stability lemma (Lemma 2) and a proven r* (no I/O).

Which side matters. Theorem 5 asks for the condition on (0, r*] with r* = (r̲⁻)^μ
(μ < 0) or (r̄⁺)^μ (μ > 0), for radii that satisfy the lemma's inequality. Any radius
that *provably* satisfies it gives a valid r*; proving the condition on (0, R] for any
R ≥ that r* proves it on (0, r*]. So what is needed is

- μ < 0: a number r with max_{i=1..n} ‖F_ĥ^{i−1} d(ln r)‖ ≤ 1 proven (the i = 1 term is
  ‖d(ln r)‖ ≤ 1 for r ≤ 1, from PG_d + G_dᵀP ≻ 0, proven); then R = an upper bound of r^μ.
  (With "≤ 1", ‖x0‖_d ≤ r keeps every F^i x0 in the unit ball, where Q_{nĥ} = 0, so
  x_n = Fⁿx0 = 0: the proof of item 1 of the lemma goes through.)
- μ > 0: a number r with Σ_{i=1..n} ‖d(−ln r) F_ĥ^{i−1} L_ĥ‖ < 1 proven (so r exceeds
  max_{‖v_i‖≤1} ‖Σ F^{i−1} L v_i‖_d); then R = an upper bound of r^μ.

The float radius of the certificate is tried first and moved inward (μ < 0: smaller r)
or outward (μ > 0: larger r) until the inequality is proven. For statements of failure
(a δ where the condition is false for *every* admissible radius), ``r_star_min`` is a
proven lower bound of the smallest admissible r*: for μ < 0 from a proof that the
inequality fails at a slightly larger r (the function is monotone); None when unknown.
"""

from __future__ import annotations

from dataclasses import dataclass

from flint import arb

from . import arb as ab


@dataclass
class VerifiedRadius:
    name: str  # "r_lower_minus" | "r_upper_plus_bound"
    value: float  # the proven radius r
    R: float  # an upper bound of r^μ: the proof must cover (0, R]
    r_star_float: float  # the float certificate's r*
    r_star_min: float | None  # proven lower bound of every admissible r*
    statement: str

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def _F_L(model):
    h = model.hhat
    n = model.n
    _, Ah, Bh, Wh = model.wh(h)
    from flint import arb_mat

    Winv = Wh.inv()
    wn = arb_mat([[Winv[n - 1, j] for j in range(n)]])
    L = Bh * wn
    F = Ah - L * model.Apow_h(Ah)
    return F, L


def _norm_le_one(model, T) -> bool:
    """Proof of ‖T‖_P ≤ 1 (P − TᵀPT ≻ 0 proven, hence ‖T‖_P < 1)."""
    P = model.P
    return ab.is_pd(P - T.transpose() * P * T)


def _norm_gt_one(model, T) -> bool:
    """Proof of ‖T‖_P > 1: a vector v with vᵀ(TᵀPT − P)v > 0."""
    P = model.P
    S = P - T.transpose() * P * T
    return ab.neg_direction(S) is not None


def verified_radius(model, r_float: float, r_star_float: float) -> VerifiedRadius | None:
    """The proven radius and R (see the module docstring), or None if no proof was found.

    Parameters
    ----------
    model : ArbModel
        The design in ball arithmetic.
    r_float, r_star_float : float
        The float certificate's radius and r*.
    """
    n, mu = model.n, model.mu_f
    F, L = _F_L(model)
    Fp = [model.I]
    for _ in range(n - 1):
        Fp.append(Fp[-1] * F)
    if model.beta is None:
        return None  # the dilation is not proven monotone in this norm
    if mu < 0:
        def holds(r: float) -> bool:
            D = model.dil(arb(r).log())
            return all(_norm_le_one(model, Fp[i] * D) for i in range(1, n))

        r = min(float(r_float), 1.0)
        for k in range(60):
            if holds(r):
                break
            r = r * (1 - ab.SLACK_LADDER[0] * 4**k)
        else:
            return None
        R = ab.upper(arb(r) ** model.mu)
        r_min = None
        if r >= 1.0:
            r_min = 1.0  # r̲⁻ ≤ 1 by definition, so every admissible r* = (r̲⁻)^μ ≥ 1
        else:
            for f in ab.SHRINK_LADDER:
                r_hi = r * (1 + f)
                D = model.dil(arb(r_hi).log())
                if any(_norm_gt_one(model, Fp[i] * D) for i in range(1, n)) or r_hi > 1:
                    # monotone: every admissible r̲⁻ < r_hi, so every r* > r_hi^μ
                    r_min = ab.lower(arb(min(r_hi, 1.0)) ** model.mu)
                    break
        return VerifiedRadius(
            "r_lower_minus", r, R, float(r_star_float), r_min,
            f"max_(i=1..n) ||F_hhat^(i-1) d(ln r)|| <= 1 proven for r = {r:.17g} "
            f"(Lemma 2, item 1), so r* = r^mu <= {R:.17g}",
        )
    terms = [Fp[i] * L for i in range(n)]

    def psi_bound(r: float):
        D = model.dil(-arb(r).log())
        tot = arb(0)
        for T in terms:
            c = ab.pnorm_sq_bound(D * T, model.P)
            if c is None:
                return None
            tot += c.sqrt()
        return tot

    r = float(r_float)
    for k in range(60):
        tot = psi_bound(r)
        if tot is not None and tot < 1:
            break
        r = r * (1 + ab.SHRINK_LADDER[0] * 4**k)
    else:
        return None
    R = ab.upper(arb(r) ** model.mu)
    return VerifiedRadius(
        "r_upper_plus_bound", r, R, float(r_star_float), _plus_lower(model, terms),
        f"sum_(i=1..n) ||d(-ln r) F_hhat^(i-1) L_hhat|| < 1 proven for r = {r:.17g}, so r "
        f"exceeds max ||sum F^(i-1) L v_i||_d (Lemma 2, item 3) and r* = r^mu <= {R:.17g}",
    )


def _plus_lower(model, terms) -> float | None:
    """μ > 0: a proven lower bound of the smallest admissible r* = (r̄⁺)^μ, from one
    element x = F^{i−1}L v (‖v‖ ≤ 1 proven) of the set whose ‖·‖_d-max r̄⁺ must exceed:
    ‖d(−ln r)x‖ ≥ 1 proven ⇒ ‖x‖_d ≥ r ⇒ every admissible r̄⁺ > r."""
    import numpy as np

    P, Ph, Pmh = model.P, model.Ph_f, model.Pmh_f
    best = None
    for T in terms:
        Tm = ab.mid(T)
        _u, sv, Wt = np.linalg.svd(Ph @ Tm @ Pmh)
        v = (Pmh @ Wt[0]) * (1 - ab.SHRINK_LADDER[0])
        va = ab.mat(v[:, None])
        if not (va.transpose() * P * va)[0, 0] <= 1:
            continue
        x = T * va
        xf = ab.mid(x)[:, 0]
        try:
            r0 = float(np.exp(model_lognorm(model, xf)))
        except Exception:  # noqa: BLE001 - a heuristic starting value only
            continue
        for f in (*ab.SHRINK_LADDER, 1e-1):
            r = r0 * (1 - f)
            y = model.dil(-arb(r).log()) * x
            if (y.transpose() * P * y)[0, 0] >= 1:
                if best is None or r > best:
                    best = r
                break
    if best is None:
        return None
    return ab.lower(arb(best) ** model.mu)


def model_lognorm(model, x) -> float:
    """Float ln‖x‖_d (a starting value for a proof; not itself proven)."""
    from ..core.dilation import Dilation

    Gd = ab.mid(model.Gd)
    return float(Dilation(Gd, ab.mid(model.P)).lognorm(x))


__all__ = ["VerifiedRadius", "verified_radius"]
