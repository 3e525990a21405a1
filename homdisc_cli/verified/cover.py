"""The k* = 1 condition of Theorem 5 proven on a cover of (0, R] (no I/O).

Δ(δ) = P − M_{δĥ}(1)ᵀ P M_{δĥ}(1) ≻ 0 for all δ in an interval is proven from a ball
enclosure of Δ over the interval (a rigorous LDLᵀ: every pivot certainly > 0). On
[0, δ_s] (δ_s < 1, when the homogeneity identities hold exactly) the enclosure is of the
scaled, cancellation-free D(δ) = Δ(δ)/(δĥ) (ArbModel.D_series), which stays away from 0
as δ → 0; above δ_s the direct form (ArbModel.Delta_direct). Intervals that are neither
proven nor disproven are bisected, widest first, until the time or box budget runs out.

Every interval of the final cover is one of

- ``proven``: Δ(δ) ≻ 0 for every δ in it, with a proven lower bound of λ_min(Δ(δ))/δ;
- ``failed``: one vector v with vᵀΔ(δ)v < 0 for every δ in it (Δ(δ) is not positive
  definite anywhere in the interval: the k = 1 condition is false there);
- ``open``: undecided within the budget.

The intervals are disjoint and their union is [0, R] (checked by :func:`check_cover`).
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..core import constants as _C
from . import arb as ab

PROVEN, FAILED, OPEN = "proven", "failed", "open"


@dataclass
class Piece:
    lo: float
    hi: float
    status: str
    form: str  # "scaled series" | "direct"
    margin: float | None = None  # proven lower bound of λ_min(Δ(δ))/δ on the piece
    witness: list | None = None  # v with vᵀΔv < 0 (failed pieces)
    witness_value: float | None = None  # an upper bound of vᵀΔ(δ)v/(vᵀv·δ) < 0
    estimate: float | None = None  # float λ_min/δ of the enclosure's midpoint (not proven)

    def to_dict(self) -> dict:
        return {k: v for k, v in self.__dict__.items() if v is not None}


@dataclass
class Cover:
    pieces: list[Piece]
    R: float
    delta_split: float
    boxes: int  # intervals evaluated
    wall_s: float
    exhausted: str | None  # "time" | "boxes" | None
    failure_points: list = None  # [{delta, v, value}] point proofs that Δ(δ) ⊁ 0
    decided_s: float | None = None  # time when every piece was decided (before refining)

    @property
    def proven(self) -> bool:
        return all(p.status == PROVEN for p in self.pieces)

    @property
    def failed(self) -> list[Piece]:
        return [p for p in self.pieces if p.status == FAILED]

    def covered(self, status: str = PROVEN) -> list[list[float]]:
        """Merged [lo, hi] ranges with the given status.

        Parameters
        ----------
        status : str, optional
            ``proven``, ``failed`` or ``open``.
        """
        out: list[list[float]] = []
        for p in self.pieces:
            if p.status != status:
                continue
            if out and out[-1][1] == p.lo:
                out[-1][1] = p.hi
            else:
                out.append([p.lo, p.hi])
        return out

    def measure(self, status: str) -> float:
        """Total length of the pieces with ``status``.

        Parameters
        ----------
        status : str
            ``proven``, ``failed`` or ``open``.
        """
        return float(sum(p.hi - p.lo for p in self.pieces if p.status == status))

    @property
    def margin(self) -> float | None:
        ms = [p.margin for p in self.pieces if p.status == PROVEN and p.margin is not None]
        return min(ms) if ms else None


def check_cover(cover: Cover) -> None:
    """Raise HomdiscError unless the pieces tile [0, R] without gaps or overlaps (a real
    check, also under ``python -O``: a gap would be an unproven δ called proven).

    Parameters
    ----------
    cover : Cover
        The cover to check.
    """
    from ..errors import HomdiscError

    ps = cover.pieces
    if not (ps and ps[0].lo == 0.0 and ps[-1].hi == cover.R):
        raise HomdiscError("certify --verified: internal error: the cover does not span "
                           f"[0, R = {cover.R}]")
    for a, b in zip(ps, ps[1:], strict=False):
        if a.hi != b.lo:
            raise HomdiscError("certify --verified: internal error: gap or overlap in the "
                               f"cover at {a.hi} / {b.lo}")
    for p in ps:
        if not p.lo < p.hi:
            raise HomdiscError(f"certify --verified: internal error: empty piece "
                               f"[{p.lo}, {p.hi}]")


def delta_direct(model, lo: float, hi: float, precond: bool = False):
    """Δ over [lo, hi] (direct form side; the one enclosure of it for the k = 1 cover and
    the one-step ratio bound of :mod:`.kstar`): from the Taylor model of E (coefficients at
    the midpoint of the piece, Lagrange remainder; :func:`.kstar.E_ball`) where it
    applies, whose width is about |E'|·(hi − lo), else from the direct form with δ as a
    ball (:meth:`ArbModel.Delta_direct`, which wraps: its pieces must be some 1000 times
    narrower where Δ is near singular, e.g. paper_si_fxt just below δ₀).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    lo, hi : float
        The δ range (units of ĥ); the Taylor model needs lo > 0.
    precond : bool, optional
        Enclose TᵀΔT (T ≈ P^{−1/2}) instead, as :meth:`ArbModel.Delta_direct`.

    Returns
    -------
    arb_mat or None
        n × n, containing Δ(δ) for every δ of [lo, hi]; None where every form fails.
    """
    from .kstar import E_ball

    E = E_ball(model, ab.interval(lo, hi)) if lo > 0 else None
    if E is None:
        return model.Delta_direct(lo, hi, precond=precond)
    return ab.sym(model.Delta_from_E(E, precond))


def _evaluate(model, lo: float, hi: float, use_series: bool) -> Piece:
    """Classify one piece. Positive definiteness is proven in the preconditioned
    coordinates TᵀΔT (ArbModel.Delta_direct), failure in the original ones."""
    pre = bool(model.precond)
    if use_series:
        S = model.D_series(lo, hi, precond=pre)
        form = "scaled series"  # D = Δ/(δĥ): λ_min(Δ)/δ ≥ ĥ·λ_min(D)
    else:
        S = delta_direct(model, lo, hi, precond=pre)
        form = "direct"
    if S is None or not ab.finite(S):
        return Piece(lo, hi, OPEN, form)
    t = ab.pd_lower_bound(S)
    hhat = float(model.hhat.lower())
    if t is not None:
        # λ_min of the original matrix ≥ t/‖T‖₂² (t: bound in the preconditioned one)
        scale = 1.0 / ab.upper(model.T_norm2_sq) if pre else 1.0
        # rounded down (1 − 1e-12): a lower bound of λ_min(Δ(δ))/δ on the piece
        margin = (hhat * t if use_series else t / hi) * scale * (1 - ab.SLACK_LADDER[0])
        m = ab.mid(S)
        lam = float(np.linalg.eigvalsh(0.5 * (m + m.T))[0]) * scale
        est = hhat * lam if use_series else lam / (0.5 * (lo + hi))
        return Piece(lo, hi, PROVEN, form, margin=margin, estimate=est)
    if lo == 0 and use_series:
        return Piece(lo, hi, OPEN, form)
    if pre:  # the witness in the original coordinates
        S = model.D_series(lo, hi) if use_series else delta_direct(model, lo, hi)
        if S is None or not ab.finite(S):
            return Piece(lo, hi, OPEN, form)
    neg = ab.neg_direction(S)
    if neg is not None:
        v, q = neg
        vv = float(v @ v)
        if use_series:
            val = ab.upper(q) * float(model.hhat.upper()) / vv  # vᵀΔv/(vᵀv δ) = ĥ vᵀDv/vᵀv
        else:
            val = ab.upper(q) / (vv * hi)
        return Piece(lo, hi, FAILED, form, witness=[float(x) for x in v], witness_value=val)
    return Piece(lo, hi, OPEN, form)


def _push_or_keep(heap, done, piece: Piece, refine: float, min_rel_width: float) -> None:
    """A decided piece goes to ``done``, or (proven with a margin below ``refine`` × its
    float estimate) back to the heap for refinement (phase 1)."""
    a, b = piece.lo, piece.hi
    m = 0.5 * (a + b)
    if (piece.status == PROVEN and refine > 0 and piece.estimate is not None
            and piece.margin < refine * piece.estimate
            and (b - a) > min_rel_width * max(b, _C.SCALE_FLOOR) and a < m < b):
        heapq.heappush(heap, (1, -(b - a), a, b, piece))
    else:
        done.append(piece)


def failure_points(model, R: float, count: int = 24) -> list[dict]:
    """Point proofs of failure: at δ on a geometric grid of [R/1000, R], a vector v (the
    float eigenvector of λ_min of the enclosure's midpoint) with vᵀΔ(δ)v certainly < 0
    (the enclosure of the point value is entirely negative). Sorted by δ.

    Parameters
    ----------
    model : ArbModel
        The design in ball arithmetic.
    R : float
        Right end of the δ range (units of ĥ).
    count : int, optional
        Number of grid points tried.
    """
    out = []
    for x in np.geomspace(R * 1e-3, R, count):
        x = float(x)
        S = model.Delta_direct(x, x)
        if S is None or not ab.finite(S):
            continue
        neg = ab.neg_direction(S)
        if neg is not None:
            v, q = neg
            out.append({"delta": x, "v": [float(t) for t in v],
                        "vT_Delta_v_upper": ab.upper(q), "vT_v": float(v @ v)})
    return out


#: pieces of [0, R] narrower than this (relative) are not split again
MIN_REL_WIDTH = 1e-10
#: the direct form of Δ(δ) is used from this fraction of R when no series bound is given
DIRECT_FROM = 1e-6


def prove_k1(model, R: float, delta_split: float | None = None, time_budget: float = 60.0,
             max_boxes: int = 200_000, initial_pieces: int = 64,
             min_rel_width: float = MIN_REL_WIDTH, refine: float = 0.5,
             progress: Callable[[float, float], None] | None = None,
             prefix_only: bool = False) -> Cover:
    """Cover [0, R] (units of ĥ) and classify each piece (see the module docstring).

    Once every piece is decided and all are proven, pieces whose proven margin is below
    ``refine`` × the float estimate at the piece are bisected again (widest first) while
    the budget lasts, so that the reported smallest margin means something (a piece is proven as
    soon as its LDLᵀ pivots are > 0, i.e. usually with a margin near 0).

    ``delta_split``: where the scaled series form hands over to the direct form (default
    min(model.series_delta, R); no series part when the homogeneity identities are not exact).
    ``progress(proven_or_failed_measure, R)`` is called now and then.

    Parameters
    ----------
    model : ArbModel
        The design in ball arithmetic.
    R : float
        Right end of the δ range (units of ĥ).
    delta_split : float, optional
        δ below which the series form is used (None: the model's).
    time_budget : float, optional
        Seconds.
    max_boxes : int, optional
        Most pieces evaluated.
    initial_pieces : int, optional
        Pieces of the first geometric cut of [0, R].
    min_rel_width : float, optional
        Pieces narrower than this (relative) are not split.
    refine : float, optional
        Margin fraction below which proven pieces are refined.
    progress : callable, optional
        Called as ``progress(decided measure, R)`` now and then.
    prefix_only : bool, optional
        Only the first proven range (0, δ₀] is wanted (all the k > 1 proof uses): the
        pieces are taken from the left instead of widest first, and those above the
        first piece that ends failed or open (too narrow to split) are left open without
        being evaluated. The pieces below are split exactly as in the full cover, so δ₀
        is the same; the rest of a cover where k = 1 fails is not classified.
    """
    t0 = time.perf_counter()
    R = float(R)
    use_series_ok = model.series is not None
    ds = min(model.series_delta, R) if delta_split is None else min(float(delta_split), R)
    if not use_series_ok:
        ds = 0.0
    # initial pieces: uniform on [0, ds] and geometric on [ds, R]
    edges: list[float] = []
    if ds > 0:
        k = max(1, initial_pieces // 4)
        edges += list(np.linspace(0.0, ds, k + 1))
    lo_direct = ds if ds > 0 else R * DIRECT_FROM
    if ds < R:
        k = max(1, initial_pieces - len(edges))
        g = list(np.geomspace(lo_direct, R, k + 1))
        g[-1] = R
        if ds > 0:
            edges += g[1:]
        else:
            edges = [0.0] + g
    edges[-1] = R
    edges = sorted(set(float(e) for e in edges))
    # heap entries (phase, −width, lo, hi, piece): phase 0 = undecided, 1 = proven but
    # to be refined for a better margin (its piece stays valid if the budget runs out)
    heap: list = []
    done: list[Piece] = []
    def key(a, b):  # heap order of undecided pieces: widest first, or leftmost first
        return a if prefix_only else -(b - a)
    for a, b in zip(edges, edges[1:], strict=False):
        heapq.heappush(heap, (0, key(a, b), a, b, None))
    boxes = 0
    exhausted = None
    settled = 0.0
    last_cb = 0.0
    decided = None
    first_stuck = math.inf  # lo of the lowest piece that ended failed or open
    while heap:
        if boxes >= max_boxes:
            exhausted = "boxes"
            break
        if time.perf_counter() - t0 > time_budget:
            exhausted = "time"
            break
        if heap[0][0] == 1:
            if decided is None:
                decided = time.perf_counter() - t0
            if any(p.status != PROVEN for p in done):
                break  # everything decided and something failed: no margin to refine
        phase, _, a, b, old = heapq.heappop(heap)
        m = 0.5 * (a + b)
        if old is not None:
            # refinement of a proven piece: both halves must be proven again, else keep it
            halves = [_evaluate(model, a, m, use_series_ok and m <= ds),
                      _evaluate(model, m, b, use_series_ok and b <= ds)]
            boxes += 2
            if all(h.status == PROVEN for h in halves) and min(
                    h.margin for h in halves) >= old.margin:
                for h in halves:
                    _push_or_keep(heap, done, h, refine, min_rel_width)
            else:
                done.append(old)
            continue
        series = use_series_ok and b <= ds
        if prefix_only and a >= first_stuck:
            done.append(Piece(a, b, OPEN, "scaled series" if series else "direct"))
            continue
        if a == 0.0 and not series:
            piece = Piece(a, b, OPEN, "direct")  # the direct form is singular at δ = 0
        else:
            piece = _evaluate(model, a, b, series)
        boxes += 1
        wide = (b - a) > min_rel_width * max(b, _C.SCALE_FLOOR)
        if piece.status == OPEN and wide and a < m < b:
            heapq.heappush(heap, (0, key(a, m), a, m, None))
            heapq.heappush(heap, (0, key(m, b), m, b, None))
            continue
        if piece.status != OPEN:
            settled += b - a
        if piece.status != PROVEN:  # failed, or open and too narrow to split
            first_stuck = min(first_stuck, a)
        _push_or_keep(heap, done, piece, refine, min_rel_width)
        if progress is not None and time.perf_counter() - last_cb > 0.2:
            progress(settled, R)
            last_cb = time.perf_counter()
    for _, _, a, b, old in heap:
        done.append(old if old is not None else Piece(
            a, b, OPEN, "scaled series" if use_series_ok and b <= ds else "direct"))
    done.sort(key=lambda p: p.lo)
    # merge neighbours of the same status and form (keep the smallest margin)
    merged: list[Piece] = []
    for p in done:
        q = merged[-1] if merged else None
        if (q is not None and q.status == p.status == PROVEN and q.form == p.form
                and q.hi == p.lo):
            q.hi = p.hi
            q.margin = min(q.margin, p.margin)
        elif q is not None and q.status == p.status == OPEN and q.hi == p.lo:
            q.hi = p.hi
        else:
            merged.append(p)
    if progress is not None:
        progress(settled, R)
    fpts = failure_points(model, R) if any(p.status != PROVEN for p in merged) else []
    wall = time.perf_counter() - t0
    if decided is None and not any(q[0] == 0 for q in heap):
        decided = wall
    return Cover(merged, R, ds, boxes, wall, exhausted, fpts, decided)
