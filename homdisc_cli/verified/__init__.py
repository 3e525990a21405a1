"""A proof of the consistency condition of Theorem 5 by ball (interval) arithmetic.

``homdisc certify --verified``: with python-flint (the Arb library; optional extra
``verified``) the k* = 1 condition

    ‖Θ_1(δ, v)v‖_d < 1 for all δ ∈ (0, r*] and all v with ‖v‖ = 1,
    i.e. Δ(δ) = P − M_{δĥ}(1)ᵀ P M_{δĥ}(1) ≻ 0 on (0, r*]   (Remark 3)

is proven on a cover of (0, R] (R ≥ r* proven, see :mod:`.radius`) by rigorous
enclosures (:mod:`.model`) and LDLᵀ positive-definiteness proofs (:mod:`.cover`), or
disproven by an interval on which one vector v has vᵀΔ(δ)v < 0. Where k* = 1 is not
proven on all of (0, R], ‖Θ_k(δ, v)v‖_d < 1 is tried for k = 2..k_max
(:mod:`.kstar`: the small-δ end from the k = 1 cover, a branch and bound over δ × sphere
for the rest); the report's ``kstar`` says what was proven, disproven or left open.

What is proven is about one exactly defined object, not quite the design as stored: the
doubles of K and P taken as exact numbers, A, B from the spec, and the *exact* G_d =
I + μG0 with G0 the exact rational solution of the design equations (μ the exact binary
value of the float). The program's float computations use the stored G_d, which differs
from that exact one by the round-off of a float solve: ``Gd_deviation_from_stored``
(max |stored − exact|), also quoted in the statement. The proof needs A^n = 0 exactly
(e^{hA} as a finite sum); a plant nilpotent only to rounding is refused.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from ..core import constants as _C
from ..errors import HomdiscError, MissingExtraError

__all__ = ["VerifiedReport", "verify_design", "require_flint", "MISSING_EXTRA", "DEFAULTS"]

#: options of ``--verified`` (precision in bits, time budget in s, most boxes, whether
#: to go on refining the proven margin once everything is decided, and the worker
#: processes of the k > 1 boxes, 0: one per CPU); the CLI and the API read them here
DEFAULTS = dict(precision=128, time_budget=60.0, max_boxes=200_000, refine_margin=False,
                workers=0)
#: with refine_margin: proven pieces whose margin is below this fraction of the float
#: estimate are bisected again while the budget lasts
REFINE_FACTOR = 0.5

MISSING_EXTRA = (
    "certify --verified needs python-flint (ball arithmetic): "
    "pip install 'homdisc[verified]'"
)


def require_flint():
    """Import python-flint or raise :class:`MissingExtraError` (exit 2 in the CLI)."""
    try:
        import flint  # noqa: F401
    except ImportError as exc:
        raise MissingExtraError(MISSING_EXTRA) from exc
    return flint


@dataclass
class VerifiedReport:
    """The proof's result; ``to_dict()`` is the ``verified`` section of certificate.json."""

    method: str
    statement: str
    verdict: str  # "proven" | "not proven: k* = 1 disproven" | "not proven"
    covered: dict
    boxes: int
    precision: int
    margin: float | None
    wall_s: float
    radius: dict | None
    identities: dict
    Gd_source: str
    Gd_deviation: float
    failure: dict | None
    k1_proven: bool
    exhausted: str | None
    pieces: list = field(default_factory=list)  # (lo, hi, status) for plots
    decided_s: float | None = None  # time until every piece was decided (the proof)
    k_gt1: str = ("not attempted by the proof: the k* > 1 statement rests on the sampled "
                  "grid only")
    kstar: dict | None = None  # the k > 1 proof (kstar.KstarResult.to_dict()), if run

    @property
    def kstar_proven(self) -> bool:
        return bool(self.kstar) and self.kstar.get("verdict") == "proven"

    @property
    def proven(self) -> bool:
        """The condition of Theorem 5 is proven: with k* = 1, or with the k of ``kstar``."""
        return self.verdict == "proven" or self.kstar_proven

    def summary(self) -> str:
        """One sentence: what the proof covers (used in the top-level verdict)."""
        pr = self.covered.get("proven", [])
        fl = self.covered.get("failed", [])
        op = self.covered.get("open", [])
        R = self.covered.get("R")

        def rng(lst):
            if not lst:
                return "nothing"
            return " ∪ ".join((f"(0, {b:.4g}]" if a == 0 else f"[{a:.4g}, {b:.4g}]")
                              for a, b in lst[:4]) + (
                f" ∪ … ({len(lst)} ranges)" if len(lst) > 4 else "")

        if self.verdict != "proven" and self.kstar_proven:
            ks = self.kstar
            b = ks["covered"]["small_delta"]
            return (f"k* = {ks['k']} proven for every δ ∈ (0, {R:.6g}] and every v on the unit "
                    f"sphere (‖Θ_{ks['k']}(δ,v)v‖_d < 1: on (0, {b['range'][1]:.4g}] from k = 1 "
                    f"proven on (0, {b['k1_proven_up_to']:.4g}], on the rest by "
                    f"{ks['boxes']} boxes; {self.precision} bits, {self.wall_s:.3g} s)")
        if self.proven:
            refined = (self.decided_s is not None
                       and self.wall_s - self.decided_s > 0.05 * max(self.wall_s, _C.REL_SLACK))
            when = (f"proof complete after {self.decided_s:.1f} s, margin refined until "
                    f"{self.wall_s:.1f} s" if refined else f"{self.wall_s:.2g} s")
            return (f"k* = 1 proven for every δ ∈ (0, {R:.6g}] and every v on the unit "
                    f"sphere ({self.boxes} boxes, {self.precision} bits, {when})")
        parts = [f"k* = 1 proven on {rng(pr)}"]
        if fl:
            parts.append(f"k* = 1 disproven on {rng(fl)}")
        if op:
            parts.append(f"open on {rng(op)}")
        if self.kstar:
            ks = self.kstar
            fr = ks["covered"]["branch_and_bound"].get("measure_fraction") or {}
            sd = ks["covered"].get("small_delta")
            tail = (f"; k* = {ks['k']}: {ks['verdict']}"
                    + (f" (proven on (0, {sd['range'][1]:.4g}] and on {fr.get('proven', 0):.1%}"
                       f" of [{sd['range'][1]:.4g}, {R:.4g}] × sphere; stopped by "
                       f"{ks['stopped_by']})" if ks["verdict"] == "open" and sd else "")
                    + (" with a witness" if ks.get("witness") else ""))
        else:
            tail = f"; k* > 1 {self.k_gt1.split(':')[0]}"
        return (f"proof covers (0, {R:.6g}]: " + "; ".join(parts) + tail)

    def to_dict(self) -> dict:
        return {
            "method": self.method,
            "statement": self.statement,
            "verdict": self.verdict,
            "covered": self.covered,
            "boxes": self.boxes,
            "precision": self.precision,
            "margin": self.margin,
            "margin_meaning": "proven lower bound of λ_min(Δ(δ))/δ over the proven δ",
            "wall_s": self.wall_s,
            "radius": self.radius,
            "identities_exact": self.identities,
            "Gd_source": self.Gd_source,
            "Gd_deviation_from_stored": self.Gd_deviation,
            "failure": self.failure,
            "k1_proven": self.k1_proven,
            "budget_exhausted": self.exhausted,
            "decided_s": self.decided_s,
            "k_gt1": self.k_gt1,
            "kstar": self.kstar,
            "summary": self.summary(),
        }


METHOD = (
    "ball arithmetic (Arb, python-flint): Δ(δ) enclosed over δ-intervals and proven "
    "positive definite by a rigorous LDLᵀ; on [0, δ_s] the scaled form Δ(δ)/δ "
    "(cancellation-free: variation of constants and a Taylor series in δ with a "
    "majorant remainder), above δ_s the direct form M_{δĥ}(1) = F + L Q_{nδĥ}(1); "
    "failure = one v with vᵀΔ(δ)v < 0 on a whole interval; radius proven separately"
)


def resolve_workers(workers: int) -> int:
    """The number of worker processes: ``workers``, or one per CPU for 0.

    Parameters
    ----------
    workers : int
        ≥ 0.
    """
    workers = int(workers)
    if workers < 0:
        raise HomdiscError(f"certify --verified: workers must be >= 0 (got {workers})")
    if workers > 0:
        return workers
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    return max(1, len(cpus) if cpus else (os.cpu_count() or 1))


def verify_design(design, r_float: float, r_star_float: float,
                  precision: int = DEFAULTS["precision"],
                  time_budget: float = DEFAULTS["time_budget"],
                  max_boxes: int = DEFAULTS["max_boxes"],
                  series_order: int | None = None, refine: float = 0.0,
                  progress: Callable[[float, float], None] | None = None,
                  k_max: int = 1, k_grid: int | None = None,
                  kstar_progress: Callable[[int, int, int, int], None] | None = None,
                  workers: int = DEFAULTS["workers"]) -> VerifiedReport:
    """Prove (or disprove) the k* = 1 condition of Theorem 5 on (0, R] for one
    Assumption-1 design (see the package docstring). ``r_float``, ``r_star_float``: the
    float certificate's radius and r* (the proven radius starts from them). The search
    stops as soon as every piece of (0, R] is decided, unless ``refine`` > 0 (then proven
    pieces with a margin below ``refine`` × the float estimate are bisected again while the
    budget lasts, for a sharper reported margin).

    ``k_max`` > 1: where k = 1 is not proven on all of (0, R], the condition
    ‖Θ_k(δ,v)v‖_d < 1 is tried for k = 2..k_max (:func:`.kstar.prove_kstar`) with the
    rest of the time and box budgets; ``k_grid`` (the float certificate's k*) gets the
    full remaining budget, smaller k only a small share (to find a failure proof).

    Parameters
    ----------
    design : Design
        A single-input design under Assumption 1.
    r_float, r_star_float : float
        The float certificate's radius and r* (the proven radius starts from them).
    precision : int, optional
        Working precision of the ball arithmetic in bits.
    time_budget : float, optional
        Wall-clock budget of the proof in seconds.
    max_boxes : int, optional
        Most boxes evaluated (δ-intervals for k = 1 and δ × sphere boxes for k > 1
        together).
    series_order : int, optional
        Order of the series form of E near δ = 0 (None: chosen from its majorant).
    refine : float, optional
        With > 0: once decided, bisect proven pieces whose margin is below this fraction of
        the float estimate while the budget lasts.
    progress : callable, optional
        Called as ``progress(decided measure, R)`` by the k = 1 cover.
    k_max : int, optional
        Largest k tried where k = 1 fails (1: the k* = 1 condition only).
    k_grid : int, optional
        The float certificate's k* (smaller k are only probed for a failure proof).
    kstar_progress : callable, optional
        Called as ``kstar_progress(k, boxes evaluated, decided, open)`` by the k > 1
        branch and bound.
    workers : int, optional
        Processes evaluating the k > 1 boxes (0: one per CPU). The verdict, the boxes
        and the counts do not depend on it.
    """
    require_flint()
    from . import arb as ab
    from .cover import FAILED, OPEN, PROVEN, check_cover, prove_k1
    from .model import ArbModel
    from .radius import verified_radius

    if int(precision) < 53:
        raise HomdiscError(f"certify --verified: precision must be >= 53 bits (got {precision})")
    if not time_budget > 0:
        raise HomdiscError(f"certify --verified: time budget must be > 0 (got {time_budget})")
    if int(max_boxes) < 1:
        raise HomdiscError(f"certify --verified: max boxes must be >= 1 (got {max_boxes})")
    workers = resolve_workers(workers)
    t0 = time.perf_counter()
    with ab.precision(int(precision)):
        model = ArbModel(design, series_order=series_order)
        if not model.A_nilpotent:
            raise HomdiscError(
                "certify --verified: A^n is not exactly 0 for the spec's A (A is nilpotent "
                "only to rounding); the proof encloses e^{hA} as the finite sum of a "
                "nilpotent A and cannot cover this plant: give A with exact entries "
                "(e.g. the chain form) or drop --verified")
        rad = verified_radius(model, r_float, r_star_float)
        if rad is None:
            wall = time.perf_counter() - t0
            return VerifiedReport(
                METHOD, "nothing proven: the radius of Lemma 2 could not be proven",
                "not proven", {"R": None, "proven": [], "failed": [], "open": []}, 0,
                int(precision), None, wall, None, model.identities, model.Gd_source,
                model.Gd_deviation, None, False, None)
        budget = max(0.0, time_budget - (time.perf_counter() - t0))
        # where k > 1 follows, only the first proven range (0, δ₀] of the k = 1 cover is
        # used: the cover stops above it
        cover = prove_k1(model, rad.R, time_budget=budget, max_boxes=int(max_boxes),
                         refine=refine, progress=progress,
                         prefix_only=int(k_max) > 1 and model.n >= 2)
        check_cover(cover)
        kres = None
        if not cover.proven and int(k_max) > 1 and model.n >= 2:
            from .kstar import prove_kstar

            left = max(0, int(max_boxes) - cover.boxes)
            kres = prove_kstar(model, rad.R, cover, int(k_max), left,
                               deadline=time.time() + max(0.0, time_budget
                                                          - (time.perf_counter() - t0)),
                               k_grid=k_grid, r_star_min=rad.r_star_min,
                               progress=kstar_progress, workers=workers)
    wall = time.perf_counter() - t0
    covered = {
        "R": rad.R,
        "units": "hhat (sampling step = delta * hhat)",
        PROVEN: cover.covered(PROVEN),
        FAILED: cover.covered(FAILED),
        OPEN: cover.covered(OPEN),
        "measure": {s: cover.measure(s) for s in (PROVEN, FAILED, OPEN)},
        "delta_split": cover.delta_split,
        # single δ where one v with vᵀΔ(δ)v < 0 was proven (point enclosures): a failure
        # of k* = 1 as certain as a failed interval, but of measure 0
        "failed_points": [float(p["delta"]) for p in (cover.failure_points or [])],
    }
    failure = None
    pts = cover.failure_points or []
    if pts:
        f0 = pts[0]
        failure = {
            "delta": f0["delta"],
            "delta_interval": [f0["delta"], f0["delta"]],
            "v": f0["v"],
            "vT_Delta_v_upper": f0["vT_Delta_v_upper"],
            "form": "direct (point enclosure)",
            "points": len(pts),
        }
    if cover.failed and (failure is None or cover.failed[0].lo <= failure["delta"]):
        p = cover.failed[0]  # the failed piece of smallest δ (inside (0, r*] if anything is)
        failure = {
            "delta_interval": [p.lo, p.hi],
            "v": p.witness,
            "vT_Delta_v_over_vTv_delta_upper": p.witness_value,
            "form": p.form,
            "points": len(pts),
        }
    if failure is not None:
        lo = failure["delta_interval"][0]
        everywhere = rad.r_star_min is not None and lo <= rad.r_star_min
        failure["for_every_admissible_radius"] = bool(everywhere)
        failure["meaning"] = (
            "for every δ in the interval, vᵀΔ(δ)v < 0: λ_min(Δ(δ)) < 0, so some v on the "
            "unit sphere has ‖Θ_1(δ,v)v‖_d > 1 — the k* = 1 condition is false"
            + (" for every admissible radius (δ ≤ the smallest admissible r*)" if everywhere
               else " inside (0, R]"))
    if cover.proven:
        verdict = "proven"
        statement = (f"for all δ ∈ (0, {rad.R:.17g}] and all v with ‖v‖ = 1: "
                     f"‖Θ_1(δ,v)v‖_d < 1 (Δ(δ) ≻ 0), with r* ≤ {rad.R:.17g} proven "
                     f"({rad.statement}); so the condition of Theorem 5 holds with k* = 1 "
                     "(for the design's stored K, P and the exact G_d of the design "
                     f"equations, from which the stored G_d differs by at most "
                     f"{model.Gd_deviation:.3g}; that the closed-form flow is the closed "
                     "loop rests on the LMI, solved to its residual)")
    else:
        verdict = "not proven: k* = 1 disproven" if failure is not None else "not proven"
        fi = failure["delta_interval"] if failure else None
        pr = cover.covered(PROVEN)
        statement = ("Δ(δ) ≻ 0 (‖Θ_1(δ,v)v‖_d < 1 for all v with ‖v‖ = 1) proven for δ in "
                     + (" ∪ ".join(f"({a:.6g}, {b:.6g}]" if a == 0 else f"[{a:.6g}, {b:.6g}]"
                                   for a, b in pr) or "no interval")
                     + ((f"; k* = 1 disproven at the single point δ = {fi[0]:.6g} "
                         "(covered.failed_points; no failed interval)" if fi[0] == fi[1] else
                         f"; k* = 1 disproven on [{fi[0]:.6g}, {fi[1]:.6g}] (covered.failed)")
                        if fi else "")
                     + "; nothing is proven for k* > 1")
        if kres is not None:
            statement = statement.replace("; nothing is proven for k* > 1", "")
            statement += "; " + kres.statement()
    return VerifiedReport(
        METHOD, statement, verdict, covered, cover.boxes, int(precision), cover.margin,
        wall, rad.to_dict(), model.identities, model.Gd_source, model.Gd_deviation,
        failure, cover.proven, cover.exhausted,
        pieces=[(p.lo, p.hi, p.status) for p in cover.pieces],
        decided_s=None if cover.decided_s is None else cover.decided_s + (wall - cover.wall_s),
        kstar=None if kres is None else kres.to_dict(),
    )
