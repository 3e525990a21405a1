"""The condition of Theorem 5 with k* ≥ 1 proven by ball arithmetic (no I/O).

    ‖Θ_k(δ, v)v‖_d < 1 for all δ ∈ (0, R] and all v with ‖v‖_d = ‖v‖_P = 1,

where Θ_k v is the k-step consistent closed loop y_{i+1} = M_{δĥ}(‖y_i‖_d) y_i, y_0 = v.

**One step on the unit sphere.** By homogeneity M_h(r) = d(ln r) M_{h r^μ}(1) d(−ln r),
so a step from y with ‖y‖_d = r is the step of the unit vector u = d(−ln r)y with the
effective δ' = δ r^μ: ‖y_{i+1}‖_d = r_i ‖M_{δ_iĥ}(1)u_i‖_d, δ_i = δ r_i^μ. The k-step
map is k applications of the one-step map u ↦ M_{δ'ĥ}(1)u with a changing δ'
(:func:`theta_log`), each enclosed with :class:`~homdisc_cli.verified.model.ArbModel`
(the scaled series form E = hG(h) for δ' ≤ δ_s, the direct form above).

**The homogeneous norm of a ball vector** (:func:`log_dnorm`). With
βP ⪯ (PG_d + G_dᵀP)/2 ⪯ β̄P (both proven, β > 0), φ(t) = ln‖d(t)z‖_P has
φ'(t) ∈ [β, β̄], so ln‖z‖_d = ln‖z‖_P/θ for some θ ∈ [β, β̄]. With a float estimate
s_m of ln‖y‖_d and z = d(−s_m)y (‖z‖_P ≈ 1):
ln‖y‖_d ∈ s_m + ln‖z‖_P · hull(1/β̄, 1/β) — tight, no iteration.

**The small-δ end** (:func:`small_delta_end`). Where k = 1 is proven on (0, δ₀] (from
:func:`~homdisc_cli.verified.cover.prove_k1`), every step from the unit sphere with
δ' ≤ δ₀ strictly decreases the norm. μ > 0: δ' = δ r^μ only shrinks as r < 1 shrinks,
so every k holds on (0, δ₀]. μ < 0: δ' grows as r shrinks; with a proven lower bound
c ∈ (0, 1) of the one-step ratio ‖M_{δ'ĥ}(1)u‖_d over δ' ∈ (0, δ₀] and the unit sphere,
by induction r_i ≥ c^i and δ_i ≤ δ c^{−|μ| i} ≤ δ₀ for i ≤ k − 1 when
δ ≤ δ₁ = δ₀ c^{|μ|(k−1)}: all k steps decrease, so ‖Θ_k v‖_d < 1 on (0, δ₁].

**Branch and bound** (:func:`prove_kstar`) over [δ₁, R] × (the unit sphere as the image
of the 2n faces of the cube [−1, 1]ⁿ under x ↦ Tx/‖Tx‖_P, T a fixed invertible matrix of
exact doubles; only the n faces x_i = +1 are searched, :func:`search_faces`): boxes are
evaluated widest first and bisected while undecided. A box is
*proven* (upper bound of ln‖Θ_k v‖_d < 0), *disproven* (lower bound ≥ 0: every (δ, v)
of the box has ‖Θ_k v‖_d ≥ 1, a failure proof for this k) or *open*. Every split is
recorded and :func:`check_boxes` replays them: the final boxes tile the domain exactly.
"""

from __future__ import annotations

import heapq
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction

import numpy as np
from flint import arb, arb_mat

from ..core import constants as _C
from ..errors import DesignError
from . import arb as ab
from . import ratio as _ratio
from . import tm2

#: δ-widths below this are not split again (the box stays open)
MIN_WIDTH = 1e-9
#: the sphere frame T must have |det T| above this times max|T|ⁿ
FRAME_DET_MIN = 1e-8
PROVEN, DISPROVEN, OPEN = "proven", "disproven", "open"
#: an enclosure that is only an upper bound U (the state may be 0, ln‖·‖_d = −∞) is the
#: ball [U − UPPER_ONLY_SPAN, U]; only its upper end is used. (A lower end like −1e300
#: would lose U: a ball's radius is stored to ~30 bits, i.e. to ±1e291 there.)
UPPER_ONLY_SPAN = 1e3
#: bisections of a piece of (0, δ₀] where the one-step ratio bound fails on it
#: (one_step_ratio_lower)
RATIO_SPLIT_DEPTH = 6
#: order of the Taylor model of E(δ) in the centred box enclosure
TAYLOR_ORDER = 8
#: orders of the expansion of E(δ') in the second-order box models (:func:`_tm_E`): the
#: terms of degree 3 … N − 1 from the coefficients at the centre, the Lagrange term from
#: the N-th coefficient over the whole δ'-range. That coefficient wraps (over
#: [0.749, 0.851] for paper_si_ft its bound is 1e9 times its size at the centre) and only
#: a high power of the δ'-radius makes it small, so where the Lagrange term is the larger
#: part of the remainder the higher order is used. Measured on δ ∈ [0.70, 0.75] × a
#: quarter of face 0 of paper_si_ft (k = 3): N = 8, 16, 24 decide it in 2 730, 1 042,
#: 810 boxes; on paper_si_fxt, where the truncation terms dominate, N = 24 costs twice
#: the time per box for 1 % fewer boxes
TM_TAYLOR_ORDER = 8
TM_TAYLOR_ORDER_HIGH = 24
#: the higher order is tried where the Lagrange term exceeds this times the other terms
LAG_FACTOR = 10.0
#: μ < 0: for δ'-ranges reaching above 1 − this, the second-order model of E is also
#: tried as E_0 (analytic) plus the range of the flow term L_hQ (≈ (1 − δ')^{β/|μ|})
FLOW_SPLIT_NEAR_1 = 0.05
#: Newton steps of the estimate s̃ of a log-norm in the second-order models
#: (:func:`_tm_lognorm`; the proof holds for every s̃, only its tightness depends on them):
#: one step from the centre's value leaves an error of third order, which the enclosure
#: s̃ + ln‖d(−s̃)w‖_P·hull(1/β̄, 1/β) takes in. Measured: a second step changes the boxes
#: of a paper_si_ft sixteenth-face × δ ∈ [0.6, 0.65] from 3 550 to 3 522 and of the
#: paper_si_fxt sub-box of ``make bench-kstar`` not at all, for 1.4–1.5 times the time
NEWTON_STEPS = 1
#: the δ'-radius that sets the grid scale of :func:`_tm_E` for a thin δ'-range, relative
#: to δ' (a point evaluation: the grid is then far finer than any box)
THIN_DELTA_REL = 1e-12
#: after each enclosed step, try the remaining steps by the ratio table alone
EARLY_TAIL = True
#: entries of Frame.coef_cache before it is emptied
COEF_CACHE_SIZE = 20000
#: boxes taken from the queue per round of the branch and bound (fixed, so the order of
#: the boxes and the verdict do not depend on the number of worker processes)
BATCH_BOXES = 256


# ------------------------------------------------------------------ enclosures
def upper_only(U: float) -> arb:
    """The ball standing for "≤ U" (see :data:`UPPER_ONLY_SPAN`).

    Parameters
    ----------
    U : float
        The upper bound (in this module: of a log-norm ln‖·‖_d).

    Returns
    -------
    arb
        The ball [U − UPPER_ONLY_SPAN, U]; only its upper end U carries information
        (:func:`is_upper_only` recognizes such a ball).
    """
    return ab.interval(U - UPPER_ONLY_SPAN, U)


def is_upper_only(x: arb) -> bool:
    """Whether ``x`` stands for an upper bound only (a ball of :func:`upper_only`).

    Parameters
    ----------
    x : arb
        An enclosure.

    Returns
    -------
    bool
        True when the radius of ``x`` is at least UPPER_ONLY_SPAN / 4; only the upper end
        of such a ball is used (a proper enclosure that wide is treated the same way).
    """
    return bool(x.rad() >= UPPER_ONLY_SPAN / 4)


def meet(a: arb | None, b: arb | None) -> arb | None:
    """The intersection of two enclosures of the same number, either of which may be an
    upper bound only (:func:`upper_only`).

    Parameters
    ----------
    a, b : arb or None
        Two enclosures of the same number (None: no enclosure).

    Returns
    -------
    arb or None
        None if both are None; the other one if one of them is None; the upper-only ball
        of the smaller upper end if both are upper-only; else the proper ball (the
        intersection of both if both are proper) with its upper end lowered to the
        smaller of the two upper ends.
    """
    if a is None or b is None:
        return a if b is None else b
    U = min(ab.upper(a), ab.upper(b))
    proper = [x for x in (a, b) if not is_upper_only(x)]
    if not proper:
        return upper_only(U)
    p = proper[0] if len(proper) == 1 else proper[0].intersection(proper[1])
    return p if ab.upper(p) <= U else ab.interval(ab.lower(p), U)


class Frame:
    """The coordinates ŷ = T⁻¹y in which the enclosures are computed: T (exact doubles,
    :func:`sphere_T`) ≈ P^{−1/2}, so P̂ = TᵀPT ≈ I and the ball vectors of the recursion
    are not inflated by the conditioning of P. Every object is the exact one transformed
    (T⁻¹ enclosed), so the enclosures are of the same exact quantities.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (:class:`~homdisc_cli.verified.model.ArbModel`); its
        proven bounds β, β̄ (``beta``, ``beta_up``) are used by the log-norm enclosures.
    """

    def __init__(self, model):
        self.model = model
        self.n = model.n
        self.T = sphere_T(model)
        self.Tinv = self.T.inv()
        self.P = ab.sym(self.T.transpose() * model.P * self.T)
        Sg = model.Gd.transpose() * model.P + model.P * model.Gd
        self.Sg0 = Sg
        self.Sg = ab.sym(self.T.transpose() * Sg * self.T)  # Tᵀ(PG_d + G_dᵀP)T
        self.I = model.I

        self.Ghat = self.Tinv * model.Gd * self.T  # T⁻¹G_dT
        # Taylor coefficients of E at a point and over a range, by (point, range): the
        # boxes of one δ-interval share their first step's (:func:`_tm_E`)
        self.coef_cache: dict = {}
        # m ↦ δ₁(m) of :func:`small_delta_end` (k = 1 proven on (0, δ₀]): a state reached
        # with ln r < 0 and effective δ ≤ δ₁(m) stays below r for its m remaining steps
        # (:func:`_settled_early`); empty: not used
        self.settle: dict[int, float] = {}
        # the remainders of the states and log-norms of :func:`tm_theta_log` become noise
        # terms (tm2.absorb), so later steps keep their cancellations; False: interval
        # remainders only (the earlier enclosure, kept to measure the difference)
        self.noise_terms = True
        # after a failed :func:`tm_theta_log`: the split weights of the state whose
        # log-norm failed (:func:`_fail_weights`), else None
        self.fail_weights: list[float] | None = None
        # the step (0 … k − 1) whose log-norm failed, with fail_weights
        self.fail_step: int | None = None
        self._nz = 0  # the next free noise term of the box being enclosed
        self._dil_w = None
        # the one-step ratio bounds (:mod:`.ratio`) for the ends of trajectories the
        # Taylor models cannot follow (made on first use); False: not used (to measure)
        self.use_ratio_table = True
        self._ratio = None

    def ratio_table(self):
        """The :class:`~homdisc_cli.verified.ratio.RatioTable` of the model (k = 1 proven
        on (0, δ₀], δ₀ = ``settle[1]`` if known), or None where it is switched off
        (``use_ratio_table = False``) or β, β̄ are not proven."""
        if not self.use_ratio_table:
            return None
        if self._ratio is None:
            m = self.model
            ok = m.beta is not None and m.beta_up is not None and m.beta > 0
            self._ratio = _ratio.RatioTable(m, self.settle.get(1)) if ok else False
        return self._ratio or None

    def dil_weights(self) -> arb_mat:
        """The n² × n matrix of (T⁻¹)_{ik}T_{kj} (row i·n + j, column k): d̂(s) = T⁻¹d(s)T
        has the entries Σ_k (T⁻¹)_{ik}T_{kj}e^{s g_k} (G_d diagonal)."""
        if self._dil_w is None:
            n = self.n
            self._dil_w = arb_mat([[self.Tinv[i, k] * self.T[k, j] for k in range(n)]
                                   for i in range(n) for j in range(n)])
        return self._dil_w

    def dil(self, s: arb) -> arb_mat:
        """T⁻¹ d(s) T for every s of the ball ``s``: T⁻¹d(s_m)T · e^{(s − s_m)T⁻¹G_dT}
        (s_m the midpoint; the wide part is not multiplied by |T⁻¹|, |T|).

        Parameters
        ----------
        s : arb
            The exponent of the dilation d(s) = e^{sG_d} (a ball).

        Returns
        -------
        arb_mat
            n × n, containing T⁻¹d(s)T for every s in the ball.
        """
        sm = arb(s.mid())
        out = self.Tinv * self.model.dil(sm) * self.T
        if s.rad() > 0:
            out = out * (self.Ghat * (s - sm)).exp()
        return out

    def E(self, dlo: float, dhi: float) -> arb_mat | None:
        """Ê = T⁻¹E(δ')T, E(δ') = M_{δ'ĥ}(1) − I, for every δ' ∈ [dlo, dhi]: the
        enclosure of :func:`E_enclosure` in the frame coordinates.

        Parameters
        ----------
        dlo, dhi : float
            The range of δ' (units of ĥ: the sampling step is δ'ĥ), 0 < dlo ≤ dhi.

        Returns
        -------
        arb_mat or None
            n × n; None where :func:`E_enclosure` fails or is not finite.
        """
        E = E_enclosure(self.model, dlo, dhi)
        if E is None or not ab.finite(E):
            return None
        return self.Tinv * E * self.T


def _mid_vec(y: arb_mat) -> arb_mat:
    return arb_mat([[arb(y[i, 0].mid())] for i in range(y.nrows())])


def log_dnorm(frame: Frame, y: arb_mat, hat: bool = False) -> arb | None:
    """A ball containing ln‖y‖_d for every vector y in the ball vector ``y`` (n × 1,
    original coordinates; with ``hat`` the frame coordinates ŷ = T⁻¹y), or None (the ball
    contains 0, or β, β̄ are not proven). The dilation is applied in the original
    coordinates (diagonal: no wrapping; with ``hat`` the thin T⁻¹d(−s)T), the P-norm in
    the frame coordinates (P̂ ≈ I).

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model with its proven β, β̄.
    y : arb_mat
        n × 1 ball vector (original coordinates; frame coordinates with ``hat``).
    hat : bool, optional
        ``y`` is given in the frame coordinates ŷ = T⁻¹y.

    Returns
    -------
    arb or None
        A ball containing ln‖y‖_d (natural logarithm of the canonical homogeneous norm of
        equation (6)) for every y in the ball; None if the ball may contain 0 (or its
        midpoint is 0), β or β̄ is not proven, or the estimate is not finite.
    """
    model = frame.model
    beta, beta_up = model.beta, getattr(model, "beta_up", None)
    if beta is None or beta_up is None or not beta > 0:
        return None
    P, Sg = model.P, frame.Sg0
    # estimate s_m of ln‖mid y‖_d: Newton on φ(s) = ½ ln(zᵀPz), z = d(−s)·y,
    # φ'(s) = −zᵀS_gz/(2zᵀPz), on midpoints in Arb (deterministic, full precision);
    # then the rigorous enclosure around it
    ym = _mid_vec(frame.T * _mid_vec(y)) if hat else _mid_vec(y)
    q0 = (ym.transpose() * P * ym)[0, 0]
    if not q0 > 0:
        return None
    g = ((beta + beta_up) / 2)
    s = arb(((q0.log() * arb(0.5)) / g).mid())
    for _ in range(40):
        z = _mid_vec(model.dil(-s) * ym)
        zt = z.transpose()
        qz = (zt * P * z)[0, 0]
        dz = (zt * Sg * z)[0, 0]
        if not (qz > 0 and dz > 0 and qz.is_finite() and dz.is_finite()):
            break
        step = arb(((qz.log() * qz) / dz).mid())
        s = s + step
        st = abs(float(step))
        if st == 0 or st < 2.0 ** (-100) * max(1.0, abs(float(s))):
            break
    if not s.is_finite():
        return None
    zh = frame.dil(-s) * y if hat else frame.Tinv * (model.dil(-s) * y)
    nz = _pnorm_ball(frame.P, zh)
    if nz is None:
        return None
    lnp = nz.log()
    inv = (arb(1) / beta_up).union(arb(1) / beta)
    out = s + lnp * inv
    if zh.nrows() and any(zh[i, 0].rad() > 0 for i in range(zh.nrows())):
        # θ is the mean of φ' = ½xᵀŜx/xᵀP̂x along x = d̂(t)ẑ, t between 0 and ln‖y‖_d − s:
        # its range over the ball (intersected with [β, β̄]) is narrower than [β, β̄]
        # where the directions of the ball vary little
        rho = max(abs(ab.lower(out - s)), abs(ab.upper(out - s)))
        X = frame.dil(arb(0, rho)) * zh
        num = (X.transpose() * frame.Sg * X)[0, 0] * arb(0.5)
        nx = _pnorm_ball(frame.P, X)
        if nx is not None:
            th = num / (nx * nx)
            lo, hi = max(ab.lower(th), ab.lower(beta)), min(ab.upper(th), ab.upper(beta_up))
            if 0 < lo <= hi:
                out = out.intersection(s + lnp * (arb(1) / arb(hi)).union(arb(1) / arb(lo)))
    return out


def _pnorm_ball(P: arb_mat, z: arb_mat) -> arb | None:
    """A ball ∋ ‖z‖_P (> 0) for every z of the ball vector, or None: √(zᵀPz) evaluated on
    the balls, intersected with the triangle inequality ‖z_m‖_P ± ‖z − z_m‖_P,
    ‖z − z_m‖_P² ≤ rᵀ|P|r (z_m the midpoints, r the radii), which does not add up
    the entries' magnitudes."""
    q = (z.transpose() * P * z)[0, 0]
    nz = q.sqrt() if q > 0 else None
    n = z.nrows()
    zm = _mid_vec(z)
    qm = (zm.transpose() * P * zm)[0, 0]
    r = arb_mat([[arb(ab.upper(abs(z[i, 0] - zm[i, 0])))] for i in range(n)])
    Pa = arb_mat([[arb(ab.upper(abs(P[i, j]))) for j in range(n)] for i in range(n)])
    e = (r.transpose() * Pa * r)[0, 0].sqrt()
    if qm > 0:
        t = qm.sqrt() + arb(0, ab.upper(e))
        if t > 0:
            nz = t if nz is None else nz.intersection(t)
    return nz


def log_dnorm_upper(frame: Frame, y: arb_mat, hat: bool = False) -> arb | None:
    """Where the ball ``y`` may contain 0 (the state may reach the origin, e.g. μ < 0
    with δ' ≥ 1): the ball :func:`upper_only` (U) with U ≥ ln‖y‖_d for every y in it,
    from ‖y‖_P² ≤ q < 1 and ln‖y‖_d ≤ ln‖y‖_P / β̄ (module docstring); ‖y‖_d may be 0,
    so only the upper end may be used (a proof of < 1, never ≥ 1).
    None if q ≥ 1. ``hat``: ``y`` in the frame coordinates.

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model with its proven β̄.
    y : arb_mat
        n × 1 ball vector (original coordinates; frame coordinates with ``hat``).
    hat : bool, optional
        ``y`` is given in the frame coordinates ŷ = T⁻¹y.

    Returns
    -------
    arb or None
        upper_only(U) with U ≥ ln‖y‖_d for every y in the ball; None unless the proven
        upper bound q of ‖y‖_P² satisfies 0 < q < 1.
    """
    yh = y if hat else frame.Tinv * y
    q = (yh.transpose() * frame.P * yh)[0, 0]
    qu = ab.upper(q)
    if not (0 < qu < 1):
        return None
    up = ab.upper(arb(qu).log() * arb(0.5) / frame.model.beta_up)
    return upper_only(up)


def E_enclosure(model, dlo: float, dhi: float) -> arb_mat | None:
    """E(δ') = M_{δ'ĥ}(1) − I for every δ' ∈ [dlo, dhi] (dlo > 0): the scaled series form
    below δ_s, the direct form above (ArbModel).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    dlo, dhi : float
        The range of δ' (units of ĥ: the sampling step is δ'ĥ), 0 < dlo ≤ dhi < ∞.

    Returns
    -------
    arb_mat or None
        n × n (original coordinates); a range across δ_s (``model.series_delta``) gives
        the hull of both forms. None for an invalid range or where an enclosure fails.
    """
    if not (dlo > 0 and dhi >= dlo and math.isfinite(dhi)):
        return None
    if model.series is not None and dhi <= model.series_delta:
        return model.E_series(dlo, dhi)
    if model.series is not None and dlo < model.series_delta:
        a = model.E_series(dlo, model.series_delta)
        b = model.E_direct(model.series_delta, dhi)
        if a is None or b is None:
            return None
        return _hull_mat(a, b)
    return model.E_direct(dlo, dhi)


def _hull_mat(a: arb_mat, b: arb_mat) -> arb_mat:
    out = arb_mat(a.nrows(), a.ncols())
    for i in range(a.nrows()):
        for j in range(a.ncols()):
            out[i, j] = a[i, j].union(b[i, j])
    return out


def theta_log(frame: Frame, dlo: float, dhi: float, u: arb_mat, k: int) -> list[arb] | None:
    """Balls containing ln‖Θ_i(δ, v)v‖_d, i = 1..k, for every δ ∈ [dlo, dhi] and every
    unit vector v in the ball ``u`` (original coordinates; the unit-sphere
    recursion of the module docstring), or None where an enclosure fails (undecided).
    Where the last step may reach the origin its ball is upper_only(U) (only U is used,
    see :func:`log_dnorm_upper`).

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model.
    dlo, dhi : float
        The range of δ (units of ĥ: the sampling step is δĥ), 0 < dlo ≤ dhi.
    u : arb_mat
        n × 1 ball of unit vectors v (‖v‖_d = ‖v‖_P = 1), original coordinates.
    k : int
        Number of steps, k ≥ 1.

    Returns
    -------
    list of arb or None
        k balls, the i-th (i = 1..k) containing ln‖Θ_i(δ, v)v‖_d = ln r_i (Θ_i of
        equation (30)); the last may be upper-only (:func:`is_upper_only`). None where a
        step cannot be enclosed.
    """
    model = frame.model
    delta = ab.interval(dlo, dhi)
    logr = arb(0)
    out = []
    for i in range(k):
        dl = delta * (model.mu * logr).exp()  # δ_i = δ r_i^μ
        E = E_ball(model, dl)  # the Taylor model, else the series / direct form
        if E is None:
            return None
        w = u + E * u
        ls = log_dnorm(frame, w)
        if ls is None and i == k - 1:  # the last step may reach the origin
            ls = log_dnorm_upper(frame, w)
            if ls is not None:
                out.append(upper_only(ab.upper(logr + arb(ab.upper(ls)))))
                return out
        if ls is None or not ls.is_finite():
            return None
        logr = logr + ls
        out.append(logr)
        u = model.dil(-ls) * w
    return out


# ------------------------------------------------------------------ mean-value form
def E_dE_direct(model, lo: float, hi: float) -> tuple[arb_mat, arb_mat] | None:
    """Enclosures of E(δ) and of its derivative E'(δ) = dE/dδ for every δ ∈ [lo, hi]
    (lo > 0), direct form E = (A_h − I) + B_h e_nᵀW_h⁻¹(Q_{nh}(1) − A_hⁿ), h = δĥ:
    dA_h/dδ = ĥAA_h, dB_h/dδ = ĥA_hB, dW_h⁻¹ = −W_h⁻¹ dW_h W_h⁻¹,
    dQ/dδ = ŝ'(δ)(QÃ − ρG_dQ) with ŝ' = sgn/(ρμ(1 + sgn·δ)) (Q = d(−ρŝ)e^{Ãŝ} of
    Corollary 1; μ < 0 and δ ≥ 1: Q = 0, dQ = 0). None where Q is not smooth on the
    interval (μ < 0 and 1 ∈ [lo, hi]) or an enclosure fails.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    lo, hi : float
        The range of δ (units of ĥ: the sampling step is h = δĥ), 0 < lo ≤ hi.

    Returns
    -------
    tuple of arb_mat or None
        (E, E'), each n × n (original coordinates); E' is the derivative with respect to
        δ (not h).
    """
    n = model.n
    if not lo > 0:
        return None
    if model.sgn < 0 and lo < 1.0 <= hi:
        return None
    delta = ab.interval(lo, hi)
    hh = model.hhat
    h = delta * hh
    Ah_m_I, Ah, Bh, _ = model.zoh(h)
    dAh = model.A * Ah * hh
    dBh = Ah * model.B * hh
    cols, dcols = [Bh], [dBh]
    for _ in range(n - 1):
        c, dc = cols[-1], dcols[-1]
        cols.append(Ah * c)
        dcols.append(dAh * c + Ah * dc)
    Wh = arb_mat([[cols[j][i, 0] for j in range(n)] for i in range(n)])
    dWh = arb_mat([[dcols[j][i, 0] for j in range(n)] for i in range(n)])
    try:
        Winv = Wh.inv()
    except (ZeroDivisionError, ValueError):
        return None
    dWinv = -(Winv * dWh * Winv)
    wn = arb_mat([[Winv[n - 1, j] for j in range(n)]])
    dwn = arb_mat([[dWinv[n - 1, j] for j in range(n)]])
    Ahn = model.Apow_h(Ah)
    dAhn = model.A * Ahn * (hh * n)
    if model.sgn < 0 and lo >= 1.0:
        Q = ab.zeros(n, n)
        dQ = ab.zeros(n, n)
    else:
        sg = arb(model.sgn)
        base = arb(1) + sg * delta
        sh = base.log() / (model.rho * model.mu)
        Q = model.dil(-model.rho * sh) * (model.At * sh).exp()
        dsh = sg / (model.rho * model.mu * base)
        dQ = (Q * model.At - model.Gd * Q * model.rho) * dsh
    R = Q - Ahn
    E = Ah_m_I + Bh * (wn * R)
    dE = dAh + dBh * (wn * R) + Bh * (dwn * R) + Bh * (wn * (dQ - dAhn))
    if not (ab.finite(E) and ab.finite(dE)):
        return None
    return E, dE


def _cauchy(a: list, b: list, N: int) -> list:
    """Product of truncated matrix power series (coefficient lists of arb_mat)."""
    out = []
    for j in range(N + 1):
        acc = None
        for i in range(j + 1):
            if i < len(a) and j - i < len(b):
                t = a[i] * b[j - i]
                acc = t if acc is None else acc + t
        out.append(acc)
    return out


def _scal(sc: list, M: arb_mat) -> list:
    return [M * c for c in sc]


def _sseries(x, N: int) -> list:
    """Coefficients 0..N of an arb_series (zeros past its length)."""
    cs = list(x.coeffs())
    return [cs[j] if j < len(cs) else arb(0) for j in range(N + 1)]


def W1_of(model):
    """W_1⁻¹ (W_1 = [B_1, A_1B_1, …, A_1^{n−1}B_1], h = 1), cached on the model.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (the inverse is stored on it as ``_W1inv``).

    Returns
    -------
    arb_mat or None
        n × n, containing the inverse of W_1 (the matrix W_h of equation (20) at h = 1);
        None if the ball matrix W_1 cannot be inverted (then nothing is cached).
    """
    c = getattr(model, "_W1inv", None)
    if c is None:
        W1 = model.wh(arb(1))[3]
        try:
            c = model._W1inv = W1.inv()
        except (ZeroDivisionError, ValueError):
            return None
    return c


def taylor_E(model, base: arb, N: int, with_Q: bool = True) -> list | None:
    """Taylor coefficients C_0..C_N (arb_mat) of E(base + t) = M_{(base+t)ĥ}(1) − I in t,
    direct form, for every point of the ball ``base`` (so C_N over an interval gives the
    Lagrange remainder). None where Q is not smooth on the ball (μ < 0, 1 in it) or G_d is
    not diagonal or the homogeneity identities are not exact. ``with_Q=False``: of
    E_0 = (A_h − I) − L_hA_hⁿ (the flow term Q_{nh}(1) left out; E = E_0 for μ < 0 and
    δ ≥ 1), analytic for every δ > 0.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (G_d diagonal, homogeneity identities exact).
    base : arb
        The expansion point δ (units of ĥ), a ball > 0: the coefficients hold for every
        point of it.
    N : int
        The highest order (N + 1 coefficients).
    with_Q : bool, optional
        Include the flow term Q_{nh}(1) (default); False: the coefficients of E_0.

    Returns
    -------
    list of arb_mat or None
        [C_0, …, C_N], each n × n (original coordinates), C_j = E^{(j)}(δ)/j! (the
        coefficient of t^j, derivatives with respect to δ); None in the cases above or
        where a coefficient is not finite.
    """
    from flint import arb_series, ctx

    n = model.n
    # W_h = d_*(ln h)W_1 needs the homogeneity identities exactly (ArbModel.identities)
    if not model.gd_diag or not model.exact_homogeneity or not base > 0:
        return None
    if with_Q and model.sgn < 0 and not (base < 1 or base > 1):
        return None
    old = ctx.cap
    ctx.cap = N + 1
    try:
        hh = model.hhat
        hs = arb_series([base * hh, hh])  # h(t)
        # A_h, B_h (finite sums: A^n = 0)
        hp = [arb_series([arb(1)])]
        for _ in range(n):
            hp.append(hp[-1] * hs)
        fact = [math.factorial(j) for j in range(n + 2)]
        Ah = [model.I * arb(0) for _ in range(N + 1)]
        Bh = [arb_mat(n, 1) for _ in range(N + 1)]
        # A_hⁿ = e^{nhA} = Σ_j (nh)^j A^j/j! (A_h = e^{hA}, A nilpotent): the same finite
        # sum, no products of series
        Ahn = [model.I * arb(0) for _ in range(N + 1)]
        for j in range(n):
            cA = _sseries(hp[j], N)
            cB = _sseries(hp[j + 1], N)
            AjB = model.Apow[j] * model.B
            nj = arb(n) ** j
            for m in range(N + 1):
                Ah[m] = Ah[m] + model.Apow[j] * (cA[m] / fact[j])
                Bh[m] = Bh[m] + AjB * (cB[m] / fact[j + 1])
                Ahn[m] = Ahn[m] + model.Apow[j] * (cA[m] * nj / fact[j])
        AhmI = [Ah[0] - model.I] + Ah[1:]
        # W_h⁻¹ = W_1⁻¹ d_*(−ln h), d_*(s) = e^{s(I − G0)} (the appendix lemma; G0 =
        # (G_d − I)/μ diagonal, exact): no inverse of a ball matrix series (its wrapping
        # grows like cond(W_h)^order)
        W1 = W1_of(model)
        if W1 is None:
            return None
        W1inv = W1
        lh = hs.log()
        dstar = [arb_mat(n, n) for _ in range(N + 1)]
        for i in range(n):
            g0 = (model.gd_eigs[i] - 1) / model.mu
            e = _sseries((lh * (g0 - 1)).exp(), N)  # h^{−(1 − g0_i)}
            for m in range(N + 1):
                dstar[m][i, i] = e[m]
        V = [W1inv * c for c in dstar]
        wn = [arb_mat([[Vm[n - 1, j] for j in range(n)]]) for Vm in V]
        if not with_Q or (model.sgn < 0 and base > 1):
            Q = [model.I * arb(0) for _ in range(N + 1)]
        else:
            sg = arb(model.sgn)
            sh = (arb_series([arb(1) + sg * base, sg])).log() / (model.rho * model.mu)
            s0 = sh.coeffs()[0]
            sig = sh - arb_series([s0])
            # d(−ρŝ): diagonal exp of scalar series
            Dm = [arb_mat(n, n) for _ in range(N + 1)]
            for i in range(n):
                e = _sseries((sh * (-model.rho * model.gd_eigs[i])).exp(), N)
                for m in range(N + 1):
                    Dm[m][i, i] = e[m]
            # e^{Ãŝ} = e^{Ãŝ0} Σ_j Ã^j σ^j / j!  (σ = ŝ − ŝ0 = O(t))
            s0m = arb(s0.mid())  # e^{Ãs0} = e^{Ãs0m} e^{Ã(s0 − s0m)}: no wrapping of a wide exp
            X0 = (model.At * s0m).exp() * (model.At * (s0 - s0m)).exp()
            Ex = [model.I * arb(0) for _ in range(N + 1)]
            Aj = model.I
            sp = arb_series([arb(1)])
            for j in range(N + 1):
                cs = _sseries(sp, N)
                for m in range(N + 1):
                    Ex[m] = Ex[m] + Aj * (cs[m] / math.factorial(j))
                Aj = Aj * model.At
                sp = sp * sig
            Ex = [X0 * c for c in Ex]
            Q = _cauchy(Dm, Ex, N)
        Rm = [Q[m] - Ahn[m] for m in range(N + 1)]
        E = _cauchy(Bh, _cauchy(wn, Rm, N), N)
        E = [AhmI[m] + E[m] for m in range(N + 1)]
    finally:
        ctx.cap = old
    if not all(ab.finite(c) for c in E):
        return None
    return E


def E_dE_taylor(model, dl: arb, N: int = 4, center: arb | None = None, frame=None):
    """Enclosures of E(δ) and E'(δ) for every δ in the ball ``dl`` from Taylor's theorem
    with the Lagrange remainder: E(c + t) = Σ_{j<N} C_j(c)t^j + C_N(ξ)t^N,
    E'(c + t) = Σ_{1≤j<N} jC_j(c)t^{j−1} + NC_N(ξ)t^{N−1} (c the midpoint of ``dl`` or
    every point of the ball ``center`` ⊂ ``dl``, C_N(ξ) enclosed by the coefficients over
    the whole ball). With ``center`` the pair (E, E') over ``center`` (from the same
    coefficients) is returned as well: ((E, E') over dl, (E, E') over center). With
    ``frame`` everything is of Ê = T⁻¹ET (the coefficients are transformed before the
    polynomial is evaluated, so the wide parts are not multiplied by |T⁻¹|, |T|). None if
    an enclosure fails.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (as :func:`taylor_E` needs it).
    dl : arb
        The ball of δ (units of ĥ), lower end > 0.
    N : int, optional
        The order of the Lagrange term (coefficients C_0..C_{N−1} at the centre, C_N over
        ``dl``).
    center : arb, optional
        The expansion point(s), a ball inside ``dl``; default the midpoint of ``dl``.
    frame : Frame, optional
        Enclose Ê = T⁻¹ET and Ê' in the frame coordinates instead of E, E'.

    Returns
    -------
    tuple or None
        (E, E') over ``dl``, each n × n arb_mat; with ``center`` the pair
        ((E, E') over ``dl``, (E, E') over ``center``); None if :func:`taylor_E` fails.
    """
    c = arb(dl.mid()) if center is None else center
    Cc = taylor_E(model, c, N)
    if Cc is None:
        return None
    if frame is not None:
        Cc = [frame.Tinv * C * frame.T for C in Cc]
    if dl.rad() > 0:
        Ci = taylor_E(model, dl, N)
        if Ci is None:
            return None
        if frame is not None:
            Ci = [frame.Tinv * C * frame.T for C in Ci]
        t = dl - c
    else:
        Ci, t = Cc, arb(0)
    E = Ci[N]
    for j in range(N - 1, -1, -1):
        E = E * t + Cc[j]
    dE = Ci[N] * N
    for j in range(N - 1, 0, -1):
        dE = dE * t + Cc[j] * j
    if center is not None:
        return (E, dE), (Cc[0], Cc[1])
    return E, dE


def E_ball(model, dl: arb) -> arb_mat | None:
    """E(δ) for every δ of the ball ``dl``: the Taylor model where it applies (the
    coefficients at the midpoint and a Lagrange remainder, :func:`E_dE_taylor`: about
    |E'|·width wide), else the scaled series / direct form (:func:`E_enclosure`).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    dl : arb
        The ball of δ (units of ĥ), lower end > 0.

    Returns
    -------
    arb_mat or None
        n × n, containing E(δ) for every δ of the ball; None where every form fails.
    """
    lo, hi = ab.lower(dl), ab.upper(dl)
    if not lo > 0:
        return None
    ed = E_dE_taylor(model, dl)
    E = ed[0] if ed is not None else E_enclosure(model, lo, hi)
    if E is None or not ab.finite(E):
        return None
    return E


def _E_dE_pair(frame: Frame, rng: arb, cen: arb):
    """((Ê, Ê') over the ball ``rng``, (Ê, Ê') over the ball ``cen`` ⊂ ``rng``), Ê = T⁻¹ET
    (frame coordinates): the Taylor model around ``cen``, else the direct form of
    :func:`E_dE_direct` (twice)."""
    model = frame.model
    if not ab.lower(rng) > 0:
        return None
    # order 8: the Lagrange term C_N(ξ)t^N over the range is wrapped (its coefficients over
    # a ball are far wider than at a point), so it must be of high order in t
    pr = E_dE_taylor(model, rng, N=TAYLOR_ORDER, center=cen, frame=frame)
    if pr is not None:
        return pr
    out = []
    for b in (rng, cen):
        ed = E_dE_direct(model, ab.lower(b), ab.upper(b))
        if ed is None:
            return None
        out.append(tuple(frame.Tinv * M * frame.T for M in ed))
    return tuple(out)


# ------------------------------------------------------------------ affine forms
@dataclass
class Aff:
    """A first-order (affine) enclosure over a box: the quantity (m × 1) at the point
    p = p_c + t of the box lies in c + L·τ, τ = (t, e), where t ∈ 𝐓 is the offset from
    the box centre and e ∈ [−1, 1]^q are the remainder symbols: each nonlinear step adds
    one symbol per component for its second-order remainder (:func:`_aff_apply`). τ is
    shared by every quantity of one box (the symbols are numbers fixed by the point p), so
    later linear maps act on the remainders exactly and they can cancel — a remainder
    carried as a box would be wrapped (multiplied by |Dφ|) at every step. c encloses the
    value at the centre; c, L are balls ("lies in" means for some members)."""

    c: arb_mat
    L: arb_mat  # m × (columns so far); missing trailing columns are 0

    def dev(self, tau: list) -> arb_mat:
        """The ball vector L·τ ∋ value − centre value (``tau``: the balls 𝐓, [−1, 1]…).

        Parameters
        ----------
        tau : list of arb
            The balls of τ: the box offsets 𝐓, then [−1, 1] per remainder symbol; only
            the first L.ncols() entries are used (the form has no later symbols).

        Returns
        -------
        arb_mat
            m × 1.
        """
        q = self.L.ncols()
        return self.L * arb_mat([[x] for x in tau[:q]])

    def range(self, tau: list) -> arb_mat:
        """The ball vector c + L·τ, containing the quantity at every point of the box.

        Parameters
        ----------
        tau : list of arb
            The balls of τ, as in :meth:`dev`.

        Returns
        -------
        arb_mat
            m × 1.
        """
        return self.c + self.dev(tau)

    def rows(self, i0: int, i1: int) -> Aff:
        """Components i0, …, i1 − 1 of the quantity as an affine form on the same symbols.

        Parameters
        ----------
        i0, i1 : int
            The first row and one past the last (as a Python slice).

        Returns
        -------
        Aff
        """
        return Aff(_rows(self.c, i0, i1), _rows(self.L, i0, i1))

    def __add__(self, o: Aff) -> Aff:
        q = max(self.L.ncols(), o.L.ncols())
        return Aff(self.c + o.c, _pad(self.L, q) + _pad(o.L, q))


def _rows(M: arb_mat, i0: int, i1: int) -> arb_mat:
    return arb_mat([[M[i, j] for j in range(M.ncols())] for i in range(i0, i1)])


def _pad(M: arb_mat, q: int) -> arb_mat:
    if M.ncols() == q:
        return M
    return arb_mat([[M[i, j] if j < M.ncols() else arb(0) for j in range(q)]
                    for i in range(M.nrows())])


def _stack(*forms: Aff) -> Aff:
    q = max(f.L.ncols() for f in forms)

    def cat(ms):
        return arb_mat([[M[i, j] for j in range(M.ncols())] for M in ms
                        for i in range(M.nrows())])
    return Aff(cat([f.c for f in forms]), cat([_pad(f.L, q) for f in forms]))


def _aff_apply(a: Aff, tau: list, val_c: arb_mat, Dc: arb_mat, Dr: arb_mat) -> Aff:
    """φ(a) as an affine form from φ over the centre ball (``val_c``), Dφ over the centre
    ball (``Dc``) and Dφ over the range of ``a`` (``Dr``; φ C¹ there). With a = c' + δa,
    c' ∈ c, δa = L'τ (members), by the mean-value theorem on the segment (inside the
    convex range): φ(a) = φ(c') + Dφ(c')L'τ + (Dφ(ξ) − Dφ(c'))δa, so
    φ(a) ∈ φ(c) + (Dφ(c)L)·τ + ρ, ρ ∈ (Dφ(range) − Dφ(c))·(L·τ-range); ρ_i = |ρ|_i e_i with
    a new symbol e_i ∈ [−1, 1] per nonzero component (appended to ``tau``)."""
    rho = (Dr - Dc) * a.dev(tau)
    L = _pad(Dc * a.L, len(tau))
    m = L.nrows()
    mags = [max(abs(ab.lower(rho[i, 0])), abs(ab.upper(rho[i, 0]))) for i in range(m)]
    new = [i for i in range(m) if mags[i] > 0]
    q = len(tau)
    out = arb_mat(m, q + len(new))
    for i in range(m):
        for j in range(q):
            out[i, j] = L[i, j]
    for col, i in enumerate(new):
        out[i, q + col] = arb(mags[i])
        tau.append(ab.interval(-1.0, 1.0))
    return Aff(val_c, out)


def _aff_range(val_c: arb_mat, rng: arb_mat, tau: list) -> Aff:
    """A quantity known only by its value over the centre ball and a range over the box:
    value ∈ c + (range − c), the whole deviation on new symbols (no linear part)."""
    m = val_c.nrows()
    q = len(tau)
    d = rng - val_c
    L = arb_mat(m, q + m)
    for i in range(m):
        L[i, q + i] = arb(max(abs(ab.lower(d[i, 0])), abs(ab.upper(d[i, 0]))))
        tau.append(ab.interval(-1.0, 1.0))
    return Aff(val_c, L)


def _sphere_jet(frame: Frame, x: arb_mat):
    """x ↦ v̂ = x/‖x‖_P̂ (frame coordinates of v = Tx/‖Tx‖_P) and its derivative
    (I − x xᵀP̂/q)/√q, q = xᵀP̂x, for every x of the ball vector ``x`` (None if q may
    be 0)."""
    xtP = x.transpose() * frame.P
    q = (xtP * x)[0, 0]
    if not q > 0:
        return None
    rq = arb(1) / q.sqrt()
    return x * rq, frame.I * rq - x * xtP * (rq * rq * rq)


def _norm_jet(frame: Frame, w: arb_mat, centre=None, dev: arb_mat | None = None):
    """ŵ ↦ (s, û) = (ln‖w‖_d, T⁻¹d(−s)w) (frame coordinates, w = Tŵ) and its derivative
    ((n + 1) × n) for every ŵ of the ball vector ``w``: by the implicit function theorem
    on ‖d(−s)w‖_P = 1, ds = 2ẑᵀP̂ d̂(−s)dŵ / ẑᵀŜẑ and dû = d̂(−s)dŵ − Ĝẑ ds, with
    ẑ = d̂(−s)ŵ = û, d̂ = T⁻¹dT, Ĝ = T⁻¹G_dT, Ŝ = Tᵀ(PG_d + G_dᵀP)T. None where the norm
    cannot be enclosed (the ball may contain 0).

    The derivative is evaluated on balls S ∋ s(ŵ), Z ∋ û(ŵ) (ŵ in the ball). With
    ``centre`` (the value over the centre ball) and ``dev`` (∋ ŵ − centre point) they are
    narrowed before: the plain S and Z = d̂(−S)ŵ ignore that s and ŵ are dependent; the
    mean-value form value(centre) + D(S, Z)·dev also encloses (s, û) and is intersected
    with them (twice)."""
    n = frame.n
    s = log_dnorm(frame, w, hat=True)
    if s is None or not s.is_finite():
        return None
    z = frame.dil(-s) * w
    beta, beta_up = frame.model.beta, frame.model.beta_up
    for it in range(3 if centre is not None else 1):
        dmin = frame.dil(-s)
        zt = z.transpose()
        den = (zt * frame.Sg * z)[0, 0]
        nz = _pnorm_ball(frame.P, z)
        if nz is not None and not den > 0:
            # Ŝ ⪰ 2βP̂ and Ŝ ⪯ 2β̄P̂ (congruence of the proven bounds): den ∈ 2[β, β̄]‖z‖²_P̂
            den = (nz * nz * arb(2)) * beta.union(beta_up)
        if not den > 0:
            return None
        Ds = (zt * frame.P * dmin) * (arb(2) / den)  # 1 × n
        Du = dmin - frame.Ghat * z * Ds
        D = arb_mat([[Ds[0, j] for j in range(n)]]
                    + [[Du[i, j] for j in range(n)] for i in range(n)])
        if it == 2 or centre is None:
            break
        mv = centre + D * dev
        s = s.intersection(mv[0, 0])
        z = arb_mat([[z[i, 0].intersection(mv[i + 1, 0])] for i in range(n)])
    val = arb_mat([[s]] + [[z[i, 0]] for i in range(n)])
    return val, D


def _box_frame(box: Box, n: int):
    """(centre point p_c as a list of floats, 𝐓 the ball vector of offsets p − p_c (exact
    differences of doubles, so p_c need not be the exact midpoint), the face coordinates
    as a function of p: x = x(p_c) + Dx·t)."""
    rng = [box.d] + list(box.x)
    pc = [0.5 * (a + b) for a, b in rng]
    T = arb_mat([[(arb(a) - arb(c)).union(arb(b) - arb(c))] for (a, b), c in zip(rng, pc,
                                                                                   strict=True)])
    j, sgn = box.face // 2, (1.0 if box.face % 2 == 0 else -1.0)
    xc = arb_mat(n, 1)
    Dx = arb_mat(n, n)
    col = 1
    for i in range(n):
        if i == j:
            xc[i, 0] = arb(sgn)
        else:
            xc[i, 0] = arb(pc[col])
            Dx[i, col] = arb(1)
            col += 1
    return pc, T, xc, Dx


def affine_theta_log(frame: Frame, box: Box, k: int) -> tuple[arb, arb_mat, arb] | None:
    """The centred (first-order Taylor model) enclosure of f(δ, p) = ln‖Θ_k(δ, v(p))v(p)‖_d
    over the box: every step of the unit-sphere recursion is carried as an affine form
    c + L·t + R in the box offsets t (δ and the face coordinates), the linear part from the
    exact chain rule at the centre, the remainder from the mean-value theorem of that one
    step (:func:`_aff_apply`); the last step as the quadratic form q = ‖y_k‖_P²
    (:func:`_last_step`). Returns (ball ⊇ f(box), the linear part of q (1 × columns; the
    first p are ∂q/∂(δ, face coordinates) at the centre, used to choose a split), q at the
    centre) or None (an enclosure fails: the plain enclosure is what remains). Where the
    final state may be 0, the ball is upper_only(U) (only U is used).

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model.
    box : Box
        The box of δ (units of ĥ) × face coordinates.
    k : int
        Number of steps, k ≥ 1.

    Returns
    -------
    tuple or None
        (ball, Lf, q_c): the arb ball ⊇ {ln‖Θ_k(δ, v)v‖_d : (δ, v) in the box} (or
        upper_only(U)); Lf the 1 × q arb_mat of the linear part of q (the first n entries
        with respect to the offsets of δ and of the n − 1 face coordinates, in their own
        units); q_c the arb ball of q at the centre.
    """
    model = frame.model
    n = frame.n
    pc, T0, xc, Dx = _box_frame(box, n)
    p = n
    T = [T0[j, 0] for j in range(p)]  # τ: the offsets, then the remainder symbols
    dform = Aff(arb_mat([[arb(pc[0])]]), arb_mat([[arb(1)] + [arb(0)] * (p - 1)]))
    xform = Aff(xc, Dx)
    X = xform.range(T)
    cen, rng = _sphere_jet(frame, xc), _sphere_jet(frame, X)
    if cen is None or rng is None:
        return None
    uform = _aff_apply(xform, T, cen[0], cen[1], rng[1])
    lform = None  # ln r_0 = 0
    mu = model.mu
    for i in range(k):
        # δ_i = δ r_i^μ = δ e^{μ ln r_i}
        if lform is None:
            dlf = dform
        else:
            a = _stack(dform, lform)
            A = a.range(T)
            ec, er = (mu * a.c[1, 0]).exp(), (mu * A[1, 0]).exp()
            vc = a.c[0, 0] * ec
            dlf = _aff_apply(a, T, arb_mat([[vc]]), arb_mat([[ec, mu * vc]]),
                             arb_mat([[er, mu * A[0, 0] * er]]))
        DL = dlf.range(T)[0, 0]
        a = _stack(dlf, uform)
        A = a.range(T)
        uc, U = _rows(a.c, 1, n + 1), _rows(A, 1, n + 1)
        pr = _E_dE_pair(frame, DL, dlf.c[0, 0])
        if pr is not None:
            # w = u + E(δ_i)u, D = [E'u | I + E]
            (Er, dEr), (Ec, dEc) = pr

            def jac(E, dE, u):
                Eu, J = dE * u, model.I + E
                return arb_mat([[Eu[r, 0]] + [J[r, j] for j in range(n)] for r in range(n)])
            wform = _aff_apply(a, T, uc + Ec * uc, jac(Ec, dEc, uc), jac(Er, dEr, U))
        else:
            # E is not differentiable on the range (μ < 0 and δ_i = 1 in it: the origin is
            # reached) or its Taylor model fails: this step only by its range
            Ec, Er = E_ball(model, dlf.c[0, 0]), E_ball(model, DL)
            if Ec is None or Er is None:
                return None
            Ec, Er = frame.Tinv * Ec * frame.T, frame.Tinv * Er * frame.T
            wc = uc + Ec * uc
            wform = _aff_range(wc, U + Er * U, T)
        if i == k - 1:
            return _last_step(frame, lform, wform, T)
        W = wform.range(T)
        nc = _norm_jet(frame, wform.c)
        nr = None if nc is None else _norm_jet(frame, W, nc[0], wform.dev(T))
        if nr is None:
            return None
        su = _aff_apply(wform, T, nc[0], nc[1], nr[1])
        sform = su.rows(0, 1)
        lform = sform if lform is None else lform + sform
        uform = su.rows(1, n + 1)
    raise AssertionError("unreachable")


def _last_step(frame: Frame, lform: Aff | None, wform: Aff, T: list):
    """The last step without a log-norm: ‖Θ_k v‖_d < 1 ⟺ ‖y_k‖_P < 1 (‖y‖_d = 1 ⟺
    ‖y‖_P = 1, and the norm is monotone along the dilation), y_k = d(ln r_{k−1})w_k, so
    q = ŷᵀP̂ŷ, ŷ = d̂(l)ŵ (l = ln r_{k−1}), is carried as an affine form:
    dq = 2ŷᵀP̂(Ĝŷ dl + d̂(l)dŵ) — a quadratic form, no division by the size of w (the
    log-norm's derivatives grow like 1/‖w‖ where the state is small). Then
    ln‖y_k‖_d ∈ ½ln q · hull(1/β̄, 1/β) (module docstring; same sign as ln q); where q may
    be 0 only the upper end ½ln q̄/β̄ (q̄ < 1) is returned, as upper_only(U)."""
    model = frame.model
    n = frame.n
    if lform is None:
        lform = Aff(arb_mat(1, 1), arb_mat(1, 1))
    a = _stack(lform, wform)
    A = a.range(T)

    def jet(l_, w):
        y = frame.dil(l_) * w
        ytP = y.transpose() * frame.P
        q = (ytP * y)[0, 0]
        dl = (ytP * frame.Ghat * y)[0, 0] * arb(2)
        dw = ytP * frame.dil(l_) * arb(2)
        return q, arb_mat([[dl] + [dw[0, j] for j in range(n)]])
    qc, Dc = jet(a.c[0, 0], _rows(a.c, 1, n + 1))
    _, Dr = jet(A[0, 0], _rows(A, 1, n + 1))
    qf = _aff_apply(a, T, arb_mat([[qc]]), Dc, Dr)
    Q = qf.range(T)[0, 0]
    inv = (arb(1) / model.beta_up).union(arb(1) / model.beta)
    Lf = _rows(qf.L, 0, 1)
    if Q > 0:
        return Q.log() * arb(0.5) * inv, Lf, qf.c[0, 0]
    qu = ab.upper(Q)
    if not 0 < qu < 1:
        return None
    up = ab.upper(arb(qu).log() * arb(0.5) / model.beta_up)
    return upper_only(up), Lf, qf.c[0, 0]


# ------------------------------------------------------------------ sphere faces
def sphere_T(model) -> arb_mat:
    """The fixed matrix T of the sphere parameterization x ↦ Tx/‖Tx‖_P: model.T ≈ P^{−1/2}
    rounded to multiples of 2⁻²⁰ of its largest entry (so that the boxes, hence the
    verdict, do not depend on the last bits of a machine's eigensolver).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (its float P^{−1/2} as ``model.T``).

    Returns
    -------
    arb_mat
        n × n, exact doubles.

    Raises
    ------
    DesignError
        If the rounded T is nearly singular (|det T| < FRAME_DET_MIN · max|T|ⁿ).
    """
    Tm = ab.mid(model.T)
    s = 2.0 ** (math.floor(math.log2(float(np.abs(Tm).max()))) - 20)
    Tq = np.round(Tm / s) * s
    if abs(np.linalg.det(Tq)) < FRAME_DET_MIN * float(np.abs(Tq).max()) ** model.n:
        raise DesignError("sphere parameterization: T is singular")
    return ab.mat(Tq)


def face_vector(frame: Frame, face: int, box: list[tuple[float, float]]) -> arb_mat | None:
    """The ball (original coordinates) of the unit vectors v = Tx/‖Tx‖_P
    (= T·x/‖x‖_P̂) for x on the face ``face`` (coordinate face // 2 fixed at ±1) with the other
    coordinates in ``box``.

    Parameters
    ----------
    frame : Frame
        The frame: its T (:func:`sphere_T`) and P̂ = TᵀPT.
    face : int
        The face, 0 … 2n − 1: coordinate face // 2 is +1 for an even, −1 for an odd
        ``face``.
    box : list of tuple of float
        The n − 1 intervals (lo, hi) of the other coordinates, in increasing coordinate
        order (lo = hi: a point).

    Returns
    -------
    arb_mat or None
        n × 1 ball (original coordinates) containing every such v (‖v‖_P = 1, hence
        ‖v‖_d = 1); None if xᵀP̂x is not proven positive.
    """
    n = frame.n
    j, sgn = face // 2, (1.0 if face % 2 == 0 else -1.0)
    xs = []
    it = iter(box)
    for i in range(n):
        xs.append(arb(sgn) if i == j else ab.interval(*next(it)))
    x = arb_mat([[c] for c in xs])
    q = (x.transpose() * frame.P * x)[0, 0]
    if not q > 0:
        return None
    return frame.T * (x * (arb(1) / q.sqrt()))


# ------------------------------------------------------------------ small-δ end
def _ratio_sq_piece(model, P, Pm, a: float, b: float, pre: bool) -> float | None:
    """A proven c_P² ∈ (0, 1] with MᵀPM ⪰ c_P²P on the δ'-piece [a, b]
    (:func:`one_step_ratio_lower`; the lower bound of
    :func:`~homdisc_cli.verified.ratio.ratio_sq_bounds`), or None where it fails."""
    c2, _ = _ratio.ratio_sq_bounds(model, P, Pm, a, b, pre, upper=False)
    return None if c2 is None else min(c2, 1.0)


def one_step_ratio_lower(model, d0: float, pieces: int = 64) -> float | None:
    """A proven c ∈ (0, 1] with ‖M_{δ'ĥ}(1)u‖_d ≥ c for every δ' ∈ (0, d0] and every u
    with ‖u‖_P = 1. On a piece [a, b] of [0, d0]: MᵀPM = P − δ'ĥD(δ') (scaled form,
    ArbModel.D_series) and ΛP − D ⪰ 0 proven give MᵀPM ⪰ (1 − bĥΛ)P, so
    ‖Mu‖_P ≥ c_P = √(1 − bĥΛ); above the series range MᵀPM − c_P²P ⪰ 0 is proven from the
    direct form of Δ. Then ln‖w‖_d ≥ ln‖w‖_P / β for ‖w‖_P ≤ 1 (module docstring).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (β, β̄ proven).
    d0 : float
        The upper end of the δ'-range (units of ĥ), > 0.
    pieces : int, optional
        Number of equal pieces [a, b] of [0, d0] on which the bounds are proven.

    Returns
    -------
    float or None
        c; None if β or β̄ is not proven or a bound fails on some piece (also when the
        first piece, starting at 0, lies outside the series range).
    """
    if model.beta is None or not model.beta > 0 or model.beta_up is None:
        return None
    worst = 1.0
    edges = [float(x) for x in np.linspace(0.0, float(d0), pieces + 1)]
    edges[-1] = float(d0)
    # in the congruence coordinates T ≈ P^{−1/2} of ArbModel (TᵀDT, P̂ = TᵀPT ≈ I):
    # ΛP̂ − TᵀDT ⪰ 0 ⟺ ΛP − D ⪰ 0, and likewise for MᵀPM − c²P
    pre = bool(model.precond)
    P = model.Phat if pre else model.P
    Pm = ab.mid(P)
    # a piece whose bound fails is bisected (at most RATIO_SPLIT_DEPTH times): the balls
    # of D and Δ over a piece are about |dD/dδ|·width wide, which can hide the bound
    stack = [(a, b, 0) for a, b in zip(edges, edges[1:], strict=False)][::-1]
    while stack:
        a, b, depth = stack.pop()
        got = _ratio_sq_piece(model, P, Pm, a, b, pre)
        if got is None:
            if depth >= RATIO_SPLIT_DEPTH:
                return None
            mid = 0.5 * (a + b)
            stack += [(mid, b, depth + 1), (a, mid, depth + 1)]
            continue
        worst = min(worst, got)
    # ‖w‖_P ≥ √worst; ln‖w‖_d ≥ min(ln‖w‖_P/β, ln‖w‖_P/β̄) (≤ 0 when ‖w‖_P ≤ 1)
    lnp = arb(worst).log() * arb(0.5)
    lower = min(ab.lower(lnp / model.beta), ab.lower(lnp / model.beta_up), 0.0)
    return ab.lower(arb(lower).exp())


def small_delta_end(model, d0: float, k: int, c: float | None) -> float | None:
    """δ₁ with ‖Θ_k v‖_d < 1 proven on (0, δ₁] from k = 1 proven on (0, d0] (module
    docstring); None if nothing follows (μ < 0 and no proven c).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (its μ).
    d0 : float
        k = 1 is proven on (0, d0] (units of ĥ).
    k : int
        Number of steps, k ≥ 1.
    c : float or None
        A proven lower bound of the one-step ratio (:func:`one_step_ratio_lower`), used
        only for μ < 0 and k > 1.

    Returns
    -------
    float or None
        δ₁ = d0 for μ > 0 or k = 1; for μ < 0 a proven lower bound of
        d0 · c^{|μ|(k−1)}; None if d0 ≤ 0, or μ < 0, k > 1 and c is None or not positive.
    """
    if d0 <= 0:
        return None
    if model.mu_f > 0 or k == 1:
        return float(d0)
    if c is None or not c > 0:
        return None
    d1 = arb(d0) * (arb(c).log() * abs(model.mu) * (k - 1)).exp()
    return ab.lower(d1)


# ------------------------------------------------------------------ branch and bound
@dataclass
class Box:
    """A box of the branch and bound: an interval of δ (units of ĥ) times a box of the
    face coordinates of one face of the cube [−1, 1]ⁿ (see :func:`face_vector`).

    Attributes
    ----------
    face : int
        0 … 2n − 1: coordinate face // 2 is +1 for an even, −1 for an odd ``face``.
    d : tuple of float
        The δ-interval (lo, hi).
    x : tuple of tuple of float
        The n − 1 intervals (lo, hi) of the other coordinates.
    """

    face: int
    d: tuple[float, float]
    x: tuple[tuple[float, float], ...]

    def key(self):
        """The hashable identity (face, d, x) of the box.

        Returns
        -------
        tuple
        """
        return (self.face, self.d, self.x)

    def widths(self, dspan: float) -> list[float]:
        """The normalized widths in the order of :meth:`halves`: the δ-width relative to
        the δ-range times 2 (the whole range counts as the width 2 of a face
        coordinate's [−1, 1]), then the widths of the face coordinates.

        Parameters
        ----------
        dspan : float
            The width R − d1 of the whole δ-range of the branch and bound.

        Returns
        -------
        list of float
            n entries, δ first.
        """
        # δ measured relative to the δ-range, the face coordinates relative to [−1, 1]
        return [(self.d[1] - self.d[0]) / dspan * 2.0] + [b - a for a, b in self.x]

    def halves(self, dim: int) -> tuple[Box, Box]:
        """The two halves of the box split at the midpoint of one dimension (both share the
        same split point, so they tile the box exactly).

        Parameters
        ----------
        dim : int
            0: δ; j ≥ 1: the face coordinate x[j − 1].

        Returns
        -------
        tuple of Box
            (lower half, upper half).
        """
        if dim == 0:
            a, b = self.d
            m = 0.5 * (a + b)
            return Box(self.face, (a, m), self.x), Box(self.face, (m, b), self.x)
        a, b = self.x[dim - 1]
        m = 0.5 * (a + b)
        xl, xr = list(self.x), list(self.x)
        xl[dim - 1], xr[dim - 1] = (a, m), (m, b)
        return Box(self.face, self.d, tuple(xl)), Box(self.face, self.d, tuple(xr))

    def volume(self) -> Fraction:
        """The exact volume: the δ-width times the widths of the face coordinates.

        Returns
        -------
        Fraction
        """
        v = Fraction(self.d[1]) - Fraction(self.d[0])
        for a, b in self.x:
            v *= Fraction(b) - Fraction(a)
        return v


@dataclass
class KstarResult:
    k: int
    verdict: str  # proven | disproven | open
    delta0: float | None  # k = 1 proven on (0, delta0]
    delta1: float | None  # small-δ lemma gives k on (0, delta1]
    c: float | None  # proven lower bound of the one-step ratio (μ < 0)
    R: float
    boxes: int
    counts: dict
    measure: dict  # fraction of [δ1, R] × faces: proven / disproven / open
    margin: float | None  # proven min (1 − ‖Θ_k v‖_d)/δ over the proven boxes
    worst_upper: float | None  # proven max ‖Θ_k v‖_d over the proven boxes
    stopped_by: str | None  # None (decided) | "boxes" | "time"
    witness: dict | None
    wall_s: float
    tried: list = field(default_factory=list)  # per k: (k, verdict, boxes)

    def statement(self) -> str:
        """What this k > 1 proof establishes, in one sentence.

        Returns
        -------
        str
        """
        k = self.k
        if self.verdict == PROVEN:
            head = (f"for all δ ∈ (0, {self.R:.17g}] and all v with ‖v‖_P = 1: "
                    f"‖Θ_{k}(δ,v)v‖_d < 1 proven, so the condition of Theorem 5 holds with "
                    f"k* = {k} (on (0, {self.delta1:.6g}] from k = 1 proven on "
                    f"(0, {self.delta0:.6g}]")
            if self.c is not None:
                head += f" and the proven one-step ratio ≥ {self.c:.6g}"
            head += f"; on [{self.delta1:.6g}, {self.R:.6g}] by {self.counts.get(PROVEN, 0)} "
            head += "proven boxes of δ × sphere"
            if self.worst_upper is not None:
                head += f", max ‖Θ_{k} v‖_d ≤ {self.worst_upper:.6g} there"
            return head + ")"
        done = "; ".join(f"k = {t['k']} {t['verdict']}" for t in self.tried)
        if self.verdict == DISPROVEN:
            return (f"k > 1 tried: {done}; ‖Θ_{k}(δ,v)v‖_d ≥ 1 proven on a box (witness), so "
                    f"k = {k} is not a valid k*; no k ≤ the largest tried is proven")
        part = ""
        if self.delta1 is not None:
            part = (f"; for k = {k}: proven on (0, {self.delta1:.6g}] (small-δ argument) "
                    f"and on {self.measure.get(PROVEN, 0):.1%} of [{self.delta1:.6g}, "
                    f"{self.R:.6g}] × sphere; the rest open (stopped by {self.stopped_by})")
        if not done and not part:
            return (f"k > 1 not tried (stopped by {self.stopped_by} before the first box); "
                    "nothing is proven for all of (0, R] with k > 1")
        return f"k > 1 tried: {done}{part}; nothing is proven for all of (0, R] with k > 1"

    def to_dict(self) -> dict:
        """The result as a plain (JSON-ready) dict, with :meth:`statement`.

        Returns
        -------
        dict
        """
        cov = {
            "R": self.R,
            "small_delta": None if self.delta1 is None else {
                "range": [0.0, self.delta1],
                "k1_proven_up_to": self.delta0,
                "one_step_ratio_lower": self.c,
                "argument": ("k = 1 proven on (0, δ₀]; μ > 0: δ' = δr^μ shrinks with the "
                             "norm; μ < 0: all k steps stay in (0, δ₀] for "
                             "δ ≤ δ₀ c^{|μ|(k−1)}"),
            },
            "branch_and_bound": {
                "delta_range": [self.delta1, self.R] if self.delta1 is not None else None,
                "sphere": ("image of the n faces x_i = +1 of [−1, 1]^n under "
                           "x ↦ Tx/‖Tx‖_P; the other half of the sphere is their negative, "
                           "where the norms are the same (the closed loop is odd)"),
                "boxes_final": self.counts,
                "measure_fraction": self.measure,
            },
        }
        return {"k": self.k, "verdict": self.verdict, "covered": cov, "margin": self.margin,
                "margin_meaning": ("proven lower bound of (1 − ‖Θ_k(δ,v)v‖_d)/δ over "
                                   "δ ∈ [δ₁, R] and every v (the branch-and-bound part)"),
                "worst_upper": self.worst_upper, "boxes": self.boxes,
                "stopped_by": self.stopped_by, "witness": self.witness,
                "wall_s": self.wall_s, "tried": self.tried,
                "statement": self.statement()}


def search_faces(n: int) -> range:
    """The faces the branch and bound covers: the n faces x_i = +1 (even numbers). The
    other n are their negatives, and the closed loop is odd: M_h(r) depends on the state
    only through r = ‖y‖_d and ‖−y‖_d = ‖y‖_d, so by induction on the steps
    Θ_k(δ, −v)(−v) = −Θ_k(δ, v)v and the two norms are equal. A proof on the faces
    x_i = +1 is a proof on the whole sphere.

    Parameters
    ----------
    n : int
        The state dimension.

    Returns
    -------
    range
        The face numbers 0, 2, …, 2n − 2 (face f has coordinate f // 2 equal to +1).
    """
    return range(0, 2 * n, 2)


def _initial_boxes(n: int, d1: float, R: float, nd: int) -> list[Box]:
    # plain IEEE arithmetic (no libm): the same edges on every machine
    dedges = [d1 + (R - d1) * i / nd for i in range(nd + 1)]
    dedges[0], dedges[-1] = d1, R
    out = []
    for face in search_faces(n):
        for a, b in zip(dedges, dedges[1:], strict=False):
            out.append(Box(face, (a, b), tuple((-1.0, 1.0) for _ in range(n - 1))))
    return out


def check_boxes(roots: list[Box], splits: list[tuple], final: list[Box], n: int,
                d1: float, R: float) -> None:
    """Raise HomdiscError unless the final boxes tile [d1, R] × (every face of
    :func:`search_faces`) exactly: the roots tile it (per face, consecutive δ-pieces from
    d1 to R, full faces), and every split replaced one current box by its two exact
    halves.

    Parameters
    ----------
    roots : list of Box
        The initial boxes.
    splits : list of tuple
        (parent, dim, left, right) for every split, in the order made.
    final : list of Box
        The final boxes (the leaves).
    n : int
        The state dimension (the faces of :func:`search_faces`, n − 1 face coordinates).
    d1, R : float
        The δ-range [d1, R] (units of ĥ).

    Raises
    ------
    HomdiscError
        If the boxes do not tile the domain (an internal error).
    """
    from ..errors import HomdiscError

    def fail(msg):
        raise HomdiscError(f"certify --verified (k*): internal error: {msg}")

    full = tuple((-1.0, 1.0) for _ in range(n - 1))
    for face in search_faces(n):
        rs = sorted((b for b in roots if b.face == face), key=lambda b: b.d)
        if not rs or rs[0].d[0] != d1 or rs[-1].d[1] != R:
            fail(f"face {face}: the δ-pieces do not span [{d1}, {R}]")
        for a, b in zip(rs, rs[1:], strict=False):
            if a.d[1] != b.d[0]:
                fail(f"face {face}: gap or overlap at δ = {a.d[1]}")
        if any(b.x != full or not b.d[0] < b.d[1] for b in rs):
            fail(f"face {face}: a root box is not the full face")
    if len(roots) != sum(1 for face in search_faces(n) for b in roots if b.face == face):
        fail("a root box on no searched face")
    cur = {b.key() for b in roots}
    if len(cur) != len(roots):
        fail("duplicate root boxes")
    for parent, dim, left, right in splits:
        if parent.key() not in cur:
            fail("a split of a box that is not in the cover")
        el, er = parent.halves(dim)
        if el.key() != left.key() or er.key() != right.key():
            fail("a split whose children are not the two halves")
        cur.remove(parent.key())
        cur.add(left.key())
        cur.add(right.key())
    fin = {b.key() for b in final}
    if fin != cur or len(fin) != len(final):
        fail("the final boxes are not the leaves of the recorded splits")


def enclose_box(frame: Frame, box: Box, k: int) -> arb | None:
    """A ball containing ln‖Θ_k(δ, v)v‖_d for every (δ, v) of the box: the enclosure of
    :func:`enclose_box_split` (the second-order Taylor model, the first-order centred form
    of :func:`affine_theta_log` and the plain ball evaluation of :func:`theta_log`, as far
    as needed; all are valid enclosures).

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model.
    box : Box
        The box of δ (units of ĥ) × face coordinates.
    k : int
        Number of steps, k ≥ 1.

    Returns
    -------
    arb or None
        The ball, possibly upper-only (:func:`is_upper_only`); None where every enclosure
        fails.
    """
    return enclose_box_split(frame, box, k)[0]


def enclose_box_split(frame: Frame, box: Box, k: int):
    """(enclosure as in :func:`enclose_box`, preferred split dimension or None): the
    second-order Taylor model (:func:`tm_theta_log`) first (kept when it gives a proper
    ball; where it applies but fails, the box gets no enclosure: the forms below are less
    tight and do not decide such boxes); where it does not apply (G_d not diagonal, β or
    β̄ not proven), the first-order centred form, and where that does not decide, the
    plain ball evaluation, intersected with what is known (all are valid enclosures).

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model.
    box : Box
        The box of δ (units of ĥ) × face coordinates.
    k : int
        Number of steps, k ≥ 1.

    Returns
    -------
    tuple
        (arb or None, int, pair of int or None): the enclosure as in
        :func:`enclose_box`, and the preferred split dimension (numbered as in
        :meth:`Box.halves`), a pair of them (split in four: the first state of the
        second-order model too spread for its log-norm) or None.
    """
    best, dim = None, None
    tm = tm_theta_log(frame, box, k)
    if tm is None and _tm_applies(frame.model):
        # the second-order model applies but fails on this box (a state too spread for
        # its log-norm): the centred and plain forms, less tight, do not decide there
        # either (measured: never over the paper configs' and an n = 2 chain's searches).
        # Split where that state spreads most.
        fw = frame.fail_weights
        if fw is None:
            return None, None
        order = [int(j) for j in np.argsort(fw)[::-1]]
        if frame.fail_step == 0 and k > 1 and len(order) > 1:
            # the first state already too spread: the box is far from decided, and its
            # halves would fail the same way; split it in four at once
            return None, (order[0], order[1])
        return None, order[0]
    if tm is not None:
        best = tm[0]
        dim = int(np.argmax(tm[1]))
        if _decided(best) or not is_upper_only(best):
            # undecided but a proper ball: the plain evaluation (which wraps over the
            # box) is not narrower at the sizes where this happens, and costs a third
            return best, dim
    else:
        aff = affine_theta_log(frame, box, k)
        if aff is not None:
            best, Lf, _ = aff
            if Lf is not None:
                # the dimension of the largest linear contribution |∂f/∂p_j|·width_j
                dim = int(np.argmax([ab.upper(abs(Lf[0, j])) * (b - a) for j, (a, b) in
                                     enumerate([box.d] + list(box.x))]))
            if _decided(best):
                return best, dim
    u = face_vector(frame, box.face, [tuple(x) for x in box.x])
    plain = theta_log(frame, box.d[0], box.d[1], u, k) if u is not None else None
    if plain is not None:
        best = meet(best, plain[-1])  # both contain the value
    return best, dim


def _pack(L: arb | None):
    """An enclosure as exact integers (midpoint and radius as mantissa, exponent) for the
    way between processes (python-flint balls do not pickle)."""
    if L is None:
        return None
    return L.mid().man_exp(), L.rad().man_exp()


def _unpack(t) -> arb | None:
    """The ball of :func:`_pack`: the same midpoint, the radius rounded up (at most by a
    relative 2⁻²⁹; the serial path goes through the same, so results do not depend on
    the number of workers)."""
    if t is None:
        return None
    (mm, me), (rm, re_) = t
    mid = arb(int(mm)) * arb(2) ** int(me)
    rad = math.ldexp(int(rm), int(re_))
    return mid + arb(0, rad) if rad else mid


#: the frame and k of the worker processes of :func:`branch_and_bound` (set before the
#: fork, inherited by the children)
_WORKER: dict = {}


def _worker_evaluate(box: Box):
    st, L, dim = _evaluate(_WORKER["frame"], box, _WORKER["k"])
    return st, _pack(L), dim


def _worker_pool(workers: int):
    """A pool of ``workers`` forked processes sharing :data:`_WORKER`, or None (one
    worker, no fork on this platform, or this is a daemon process, which may not have
    children: the boxes are evaluated here)."""
    if workers <= 1:
        return None
    import multiprocessing as mp
    if mp.current_process().daemon:
        return None
    try:
        ctx = mp.get_context("fork")
    except ValueError:
        return None
    return ctx.Pool(workers)


def _decided(L: arb | None) -> bool:
    return L is not None and (bool(L < 0) or (bool(L >= 0) and not is_upper_only(L)))


def _evaluate(frame, box: Box, k: int):
    """(status, enclosure, preferred split dimension or None) of a box."""
    L, dim = enclose_box_split(frame, box, k)
    if L is None:
        return OPEN, None, dim
    if L < 0:
        return PROVEN, L, dim
    if L >= 0:
        return DISPROVEN, L, dim
    return OPEN, L, dim


def probe_points(model, k: int, d1: float, R: float, nd: int = 12, nx: int = 5,
                 deadline: float | None = None, max_points: int | None = None):
    """A failure proof at a point: thin enclosures of ln‖Θ_k(δ, v)v‖_d on a deterministic
    grid (δ = d1 + (R − d1)i/nd, the face coordinates on an nx-point grid of [−1, 1]),
    largest δ first; the first point whose enclosure is certainly ≥ 0 is returned as
    (Box of zero width, ball), else None. Points evaluated are counted as boxes (at most
    ``max_points``).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    k : int
        Number of steps, k ≥ 1.
    d1, R : float
        The δ-range [d1, R] (units of ĥ); points with δ ≤ 0 are skipped.
    nd : int, optional
        Number of δ-intervals of the grid (nd + 1 values of δ, from R down to d1).
    nx : int, optional
        Grid points per face coordinate (nx > 1: evenly spaced over [−1, 1] with both
        ends; otherwise only 0).
    deadline : float, optional
        Wall-clock time (``time.time()``, seconds) after which the search stops.
    max_points : int, optional
        The largest number of points evaluated.

    Returns
    -------
    tuple
        (hit, count): hit is (Box, arb), the point as a box of zero width and the ball
        (≥ 0) of ln‖Θ_k(δ, v)v‖_d, or None; count is the number of points evaluated.
    """
    frame = Frame(model)
    n = model.n
    ds = [d1 + (R - d1) * i / nd for i in range(nd, -1, -1)]
    ds[0] = R
    xs = [-1.0 + 2.0 * j / (nx - 1) for j in range(nx)] if nx > 1 else [0.0]
    count = 0
    for d in ds:
        if not d > 0:
            continue
        for face in search_faces(n):
            for idx in np.ndindex(*([len(xs)] * (n - 1))):
                if deadline is not None and time.time() > deadline:
                    return None, count
                if max_points is not None and count >= max_points:
                    return None, count
                x = tuple((xs[i], xs[i]) for i in idx)
                b = Box(face, (d, d), x)
                u = face_vector(frame, face, list(x))
                count += 1
                if u is None:
                    continue
                logs = theta_log(frame, d, d, u, k)
                if logs is not None and logs[-1] >= 0:
                    return (b, logs[-1]), count
    return None, count


def branch_and_bound(model, k: int, d1: float, R: float, max_boxes: int, deadline: float,
                     initial_delta_pieces: int = 16, min_width: float = MIN_WIDTH,
                     progress: Callable[[int, int, int], None] | None = None,
                     stop_on_disproof: bool = True, settle: dict[int, float] | None = None,
                     workers: int = 1):
    """Boxes of [d1, R] × faces classified for this k (widest first, bisected while open
    along the dimension the enclosure prefers, else the widest normalized one). Returns
    (final boxes with status and bounds, splits, roots, boxes evaluated, stopped_by,
    first disproven box).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    k : int
        Number of steps, k ≥ 1.
    d1, R : float
        The δ-range [d1, R] (units of ĥ), d1 < R.
    max_boxes : int
        The largest number of box evaluations.
    deadline : float
        Wall-clock time (``time.time()``, seconds) after which no box is evaluated.
    initial_delta_pieces : int, optional
        Number of equal δ-pieces of the root boxes (per face).
    min_width : float, optional
        A box is not split along a dimension whose width is below this (for δ: twice
        the δ-width, units of ĥ); a box too small along every dimension stays open.
    progress : callable, optional
        ``progress(evaluated, final boxes, boxes waiting)``, called at most every 0.5 s.
    stop_on_disproof : bool, optional
        Stop at the first disproven box (default); False: go on classifying.
    settle : dict, optional
        m ↦ δ₁(m) (:func:`small_delta_end` for m steps, from k = 1 proven on (0, δ₀]):
        a box whose states reach ln r < 0 with effective δ ≤ δ₁(m) before their last m
        steps is proven there (:func:`_settled_early`). None: not used.
    workers : int, optional
        Processes that evaluate the boxes (forked; 1: this process). The boxes are taken
        from the queue in rounds of :data:`BATCH_BOXES` and their results applied in
        queue order, so the boxes, the verdict and the counts are the same for every
        number of workers.

    Returns
    -------
    tuple
        (done, splits, roots, evaluated, stopped, disproof): done the list of
        (Box, status, arb or None) of all final boxes (the ones never evaluated are
        open with None); splits the (parent, dim, left, right) tuples for
        :func:`check_boxes`; roots the initial boxes; evaluated the number of box
        evaluations; stopped None, "boxes" or "time"; disproof (Box, arb) of the first
        disproven box or None.
    """
    n = model.n
    frame = Frame(model)
    frame.settle = {int(m): float(t) for m, t in (settle or {}).items() if t and t > 0}
    roots = _initial_boxes(n, d1, R, initial_delta_pieces)
    dspan = R - d1
    heap = []
    for i, b in enumerate(roots):
        heapq.heappush(heap, (-max(b.widths(dspan)), i, b))
    seq = len(roots)
    done: list[tuple[Box, str, arb | None]] = []
    splits = []
    evaluated = 0
    stopped = None
    disproof = None
    last = 0.0
    _WORKER.clear()
    _WORKER.update(frame=frame, k=k)
    pool = _worker_pool(int(workers))
    halt = False
    try:
        while heap and not halt:
            if evaluated >= max_boxes:
                stopped = "boxes"
                break
            if time.time() > deadline:
                stopped = "time"
                break
            batch = [heapq.heappop(heap)
                     for _ in range(min(BATCH_BOXES, max_boxes - evaluated, len(heap)))]
            boxes = [b for _, _, b in batch]
            if pool is None:
                results = [_worker_evaluate(b) for b in boxes]
            else:
                results = pool.map(_worker_evaluate, boxes,
                                   chunksize=1)
            for j, (box, (st, L, pdim)) in enumerate(zip(boxes, results, strict=True)):
                L = _unpack(L)
                evaluated += 1
                if st == DISPROVEN:
                    done.append((box, st, L))
                    if disproof is None:
                        disproof = (box, L)
                    if stop_on_disproof:
                        stopped = None
                        halt = True
                        # the rest of the round counts as not evaluated
                        for entry in batch[j + 1:]:
                            heapq.heappush(heap, entry)
                        break
                    continue
                if st == PROVEN:
                    done.append((box, st, L))
                    continue
                children = _split(box, pdim, dspan, min_width, splits)
                if children is None:
                    done.append((box, OPEN, L))
                    continue
                for c in children:
                    heapq.heappush(heap, (-max(c.widths(dspan)), seq, c))
                    seq += 1
            if progress is not None and time.time() - last > 0.5:
                progress(evaluated, len(done), len(heap))
                last = time.time()
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        _WORKER.clear()
    if progress is not None:  # the final count, however short the search was
        progress(evaluated, len(done), len(heap))
    for _, _, b in heap:
        done.append((b, OPEN, None))
    return done, splits, roots, evaluated, stopped, disproof


def _split(box: Box, pdim, dspan: float, min_width: float, splits: list) -> list | None:
    """The children of an undecided box (:func:`branch_and_bound`): halves along the
    preferred dimension ``pdim`` (the enclosure's choice; None: the widest normalized
    one, also where ``pdim`` is below ``min_width``), or quarters along both dimensions
    of a pair ``pdim`` (:func:`enclose_box_split`), each bisection recorded in
    ``splits``. None where the box is too small along every dimension."""
    def one(b, dim):
        w = b.widths(dspan)
        d = int(np.argmax(w)) if dim is None else dim
        if w[d] * (dspan if d == 0 else 1.0) < min_width:
            d = int(np.argmax(w))
        if w[d] * (dspan if d == 0 else 1.0) < min_width:
            return None
        left, right = b.halves(d)
        splits.append((b, d, left, right))
        return [left, right]
    if not isinstance(pdim, tuple):
        return one(box, pdim)
    first = one(box, pdim[0])
    if first is None:
        return None
    out = []
    for h in first:
        more = one(h, pdim[1])
        out.extend([h] if more is None else more)
    return out


def prove_kstar(model, R: float, k1_cover, k_max: int, max_boxes: int, deadline: float,
                k_min: int = 2, k_grid: int | None = None, probe_boxes: int = 2000,
                r_star_min: float | None = None, progress=None,
                workers: int = 1) -> KstarResult:
    """The smallest k in [k_min, k_max] proven for all of (0, R] and every v, trying k in
    increasing order; a k with a disproven box is abandoned (its witness kept), a k left
    open by the budget ends the search (verdict open). ``k1_cover``: the k = 1 cover
    (its proven range starting at 0 is δ₀). ``k_grid``: the float certificate's k*; a
    k below it gets at most ``probe_boxes`` boxes (enough to find a failure proof where
    the grid fails) and, left open, the search goes on with k + 1.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    R : float
        The proven radius: the δ-range is (0, R] (units of ĥ).
    k1_cover : Cover
        The k = 1 cover of :func:`~homdisc_cli.verified.cover.prove_k1`.
    k_max : int
        The largest k tried.
    max_boxes : int
        Budget of boxes over all k (probe points and branch-and-bound evaluations).
    deadline : float
        Wall-clock time (``time.time()``, seconds) after which the search stops.
    k_min : int, optional
        The smallest k tried (values below 1 count as 1).
    k_grid : int, optional
        The float certificate's k*.
    probe_boxes : int, optional
        The budget of a k below ``k_grid``.
    r_star_min : float, optional
        The smallest admissible r*: a witness records whether its δ-interval lies in
        (0, r_star_min].
    progress : callable, optional
        ``progress(k, boxes so far, final boxes, boxes waiting)`` during the branch and
        bound.
    workers : int, optional
        Processes of the branch and bound (:func:`branch_and_bound`; the result does not
        depend on it).

    Returns
    -------
    KstarResult or None
        The result of the last k tried (verdict proven, disproven or open, with the
        earlier k in ``tried``); None if no k was tried (k_max < max(1, k_min)).
    """
    t0 = time.time()
    pr = k1_cover.covered("proven")
    d0 = pr[0][1] if pr and pr[0][0] == 0.0 else 0.0
    c = one_step_ratio_lower(model, d0) if (d0 > 0 and model.mu_f < 0) else None
    tried = []
    boxes_total = 0
    last = None
    for k in range(max(1, k_min), int(k_max) + 1):
        d1 = small_delta_end(model, d0, k, c)
        if d1 is None or d1 <= 0:
            last = KstarResult(k, OPEN, d0 or None, None, c, R, boxes_total, {}, {}, None,
                               None, "small-delta end not proven", None, time.time() - t0,
                               tried)
            break
        d1 = min(d1, R)
        budget = max_boxes - boxes_total
        probe = k_grid is not None and k < k_grid
        if probe:
            budget = min(budget, probe_boxes)
        pt, npts = (probe_points(model, k, d1, R, deadline=deadline,
                                 max_points=max(0, budget // 4)) if d1 < R else (None, 0))
        boxes_total += npts
        budget = max(0, budget - npts)
        if pt is not None:
            done, splits, roots, ev, stopped, disp = [], [], [], 0, None, pt
        elif d1 >= R:
            done, splits, roots, ev, stopped, disp = [], [], [], 0, None, None
        else:
            def cb(ev, nd, no, k=k, before=boxes_total):
                if progress is not None:
                    progress(k, before + ev, nd, no)
            settle = {m: small_delta_end(model, d0, m, c) for m in range(1, k)}
            done, splits, roots, ev, stopped, disp = branch_and_bound(
                model, k, d1, R, budget, deadline, progress=cb, settle=settle,
                workers=workers)
            if disp is None:  # bookkeeping only matters when it is used for a proof
                check_boxes(roots, splits, [b for b, _, _ in done], model.n, d1, R)
        boxes_total += ev
        counts = {s: sum(1 for _, st, _ in done if st == s) for s in (PROVEN, DISPROVEN, OPEN)}
        total = sum((b.volume() for b in roots), Fraction(0)) or Fraction(1)
        meas = {s: float(sum((b.volume() for b, st, _ in done if st == s), Fraction(0)) / total)
                for s in (PROVEN, DISPROVEN, OPEN)}
        margin, worst = None, None
        pv = [(b, L) for b, st, L in done if st == PROVEN]
        if pv:
            # from the upper end only: the exp of an upper-only ball [U − 1000, U] is a
            # wide ball whose upper end can exceed e^U (and 1) by its rounding
            ups = [(b, arb(ab.upper(L)).exp()) for b, L in pv]
            margin = min(ab.lower((arb(1) - e) / arb(b.d[1])) for b, e in ups)
            worst = max(ab.upper(e) for _, e in ups)
        witness = None
        if disp is not None:
            b, L = disp
            fr = Frame(model)
            vb = face_vector(fr, b.face, [tuple(x) for x in b.x])
            inside = r_star_min is not None and b.d[1] <= r_star_min
            witness = {"delta": list(b.d), "face": b.face, "face_box": [list(x) for x in b.x],
                       "v_mid": None if vb is None else [float(vb[i, 0].mid())
                                                         for i in range(model.n)],
                       "norm_lower": ab.lower(L.exp()),
                       "for_every_admissible_radius": bool(inside),
                       "meaning": (f"every δ in the interval and every v of the face box "
                                   f"have ‖Θ_{k}(δ,v)v‖_d ≥ {ab.lower(L.exp()):.6g} ≥ 1"
                                   + (" (δ ≤ the smallest admissible r*)" if inside
                                      else " (δ inside (0, R])"))}
            verdict = DISPROVEN
        elif counts[OPEN] == 0 and stopped is None:
            verdict = PROVEN
        else:
            verdict = OPEN
        tried.append({"k": k, "verdict": verdict, "boxes": ev + npts,
                      **({"witness": witness} if witness else {})})
        last = KstarResult(k, verdict, d0, d1, c, R, boxes_total, counts, meas, margin, worst,
                           stopped, witness, time.time() - t0, tried)
        if verdict == PROVEN or (verdict == OPEN and not probe):
            break
        if boxes_total >= max_boxes or time.time() > deadline:
            break
    return last


# ------------------------------------------------------------------ second-order models
def _tm_dil_fast(frame: Frame, s, v: list) -> list | None:
    """d̂(s)v̂ as T⁻¹(d(s)(Tv̂)): the same polynomial as :func:`_tm_dil`, but the remainder
    inflated by |T⁻¹|·|T| (for the approximate Newton steps only)."""
    y = tm2.matvec(frame.T, v)
    out = []
    for i, gi in enumerate(frame.model.gd_eigs):
        e = s.scale(gi).exp()
        if e is None:
            return None
        out.append(y[i] * e)
    return tm2.matvec(frame.Tinv, out)


def _tm_dil(frame: Frame, s, v: list) -> list | None:
    """d̂(s)v̂ = T⁻¹d(s)T v̂ for Taylor models s (scalar) and v̂ (vector), d(s) = diag(e^{s g_i})
    (G_d diagonal). The matrix d̂(s) is formed first (entries Σ_k (T⁻¹)_{ik}T_{kj}e^{s g_k}):
    the remainder of v̂ is then multiplied by the moderate entries of d̂(s), not by
    |T⁻¹|·|T| (which would inflate it by the conditioning of P)."""
    n = frame.n
    es = []
    for gi in frame.model.gd_eigs:
        e = s.scale(gi).exp()
        if e is None:
            return None
        es.append(e)
    if frame.noise_terms:
        # the exponentials' third-order remainders as noise terms: the products below
        # multiply them by the entries' centres, not by their whole ranges
        es, frame._nz = tm2.absorb(es, frame._nz)
    # the n² entries d̂_ij = Σ_k (T⁻¹)_{ik}T_{kj} e_k as one ball-matrix product: rows
    # (i, j), columns the coefficients (c, g, H, r) of the models e_k
    W = frame.dil_weights()
    D = tm2.matvec(W, es)
    out = []
    for i in range(n):
        acc = None
        for j in range(n):
            t = D[i * n + j] * v[j]
            acc = t if acc is None else acc + t
        out.append(acc)
    return out


def _tm_mid(t: tm2.TM) -> tm2.TM:
    """The polynomial of ``t`` with its coefficients' midpoints (no remainder): a fixed
    real polynomial."""
    return tm2.TM(arb(t.c.mid()), [arb(x.mid()) for x in t.g], [arb(x.mid()) for x in t.H],
                  arb(0), [arb(x.mid()) for x in t.e])


def _tm_lognorm(frame: Frame, w: list):
    """Taylor model of s = ln‖w‖_d (w = Tŵ, ŵ the Taylor-model vector ``w``): a real
    polynomial s̃ from NEWTON_STEPS Newton steps on ½ln‖d(−s)w‖²_P = 0 in Taylor-model
    arithmetic (its accuracy does not matter for the proof), then the enclosure
    s ∈ s̃ + ln‖d(−s̃)w‖_P · hull(1/β̄, 1/β) (module docstring: valid for every real s̃),
    in which ln‖d(−s̃)w‖_P is small of third order. None where the norm cannot be
    enclosed (the state may be 0)."""
    model = frame.model
    n = frame.n
    m = w[0].m
    wc = arb_mat([[w[i].c] for i in range(n)])
    s0 = log_dnorm(frame, wc, hat=True)
    if s0 is None or not s0.is_finite():
        return None
    st = tm2.TM.const(arb(s0.mid()), m)
    for _ in range(NEWTON_STEPS):
        z = _tm_dil_fast(frame, -st, w)
        if z is None:
            return None
        lq = tm2.quad_form(frame.P, z).log_approx()
        if lq is None:
            return None
        zc = arb_mat([[arb(z[i].c.mid())] for i in range(n)])
        num = (zc.transpose() * frame.Sg * zc)[0, 0]
        den = (zc.transpose() * frame.P * zc)[0, 0]
        if not (num > 0 and den > 0):
            return None
        th = arb((num / den * arb(0.5)).mid())  # φ'(s) at the centre
        st = _tm_mid(st + lq.scale(arb(0.5) / th))
    z = _tm_dil(frame, -st, w)
    if z is None:
        return None
    lq = tm2.quad_form(frame.P, z).log()
    if lq is None:
        return None
    phi = lq.scale(arb(0.5))
    lo, hi = arb(1) / model.beta_up, arb(1) / model.beta
    thm = arb(((lo + hi) / 2).mid())
    thr = max(ab.upper(hi - thm), ab.upper(thm - lo))
    s = st + phi.scale(thm)
    s.r = s.r + arb(0, ab.upper(abs(phi.range())) * thr)
    return s


def _LQ_range(model, rng: arb) -> arb_mat | None:
    """L_hQ_{nh}(1) = B_h e_nᵀW_h⁻¹Q for every δ of the ball ``rng`` (h = δĥ), the flow
    term of E = E_0 + L_hQ: W_h⁻¹ = W_1⁻¹d_*(−ln h) (no inverse of a ball matrix), Q by
    ArbModel.Q1 (for μ < 0 near δ = 1 the proven bound ‖Q‖_P ≤ e^{−(ρβ−ε)ŝ}, 0 for δ ≥ 1)."""
    n = model.n
    lo, hi = ab.lower(rng), ab.upper(rng)
    # W_h = d_*(ln h)W_1 needs the homogeneity identities exactly (as taylor_E)
    if not lo > 0 or not model.gd_diag or not model.exact_homogeneity:
        return None
    Q = model.Q1(rng, lo, hi)
    W1inv = W1_of(model)
    if Q is None or W1inv is None:
        return None
    h = rng * model.hhat
    _, _, Bh, _ = model.zoh(h)
    lh = h.log()
    ds = arb_mat(n, n)
    for i in range(n):
        ds[i, i] = (lh * ((model.gd_eigs[i] - 1) / model.mu - 1)).exp()
    V = W1inv * ds
    wn = arb_mat([[V[n - 1, j] for j in range(n)]])
    out = Bh * (wn * Q)
    return out if ab.finite(out) else None


def _tm_E(frame: Frame, dl: tm2.TM, N: int | None = None, with_Q: bool = True):
    """Ê(δ') = T⁻¹E(δ')T for the Taylor model δ' as (C_0, C_1, C_2, t, R): E(c + t) =
    C_0 + C_1 t + C_2 t² + R, C_j the Taylor coefficients at the point c (the grid point
    next to the midpoint of δ'), t = δ' − c,
    |R_rc| ≤ Σ_{3≤j<N} |C_j|_rc ρ^j + |C_N(range)|_rc ρ^N (ρ ≥ |t|, Lagrange remainder with
    the coefficients over the range of δ': the hull over its grid cells). Where that fails
    (μ < 0 and δ' = 1 in the range: E is not analytic there) and for ranges reaching
    near 1: the Taylor model of the analytic E_0 (``with_Q=False``) with the flow term
    L_hQ over the range (:func:`_LQ_range`, small near δ' = 1) added to R.
    ``with_Q=False``: E_0 only. None where every way fails. ``N``: the order; None:
    TM_TAYLOR_ORDER, and TM_TAYLOR_ORDER_HIGH where the Lagrange term is the larger part
    of R (it wraps; the other terms are the true size of the neglected terms)."""
    model = frame.model
    drng = dl.range()
    lo0, hi0 = ab.lower(drng), ab.upper(drng)
    if not (lo0 > 0 and math.isfinite(hi0)):
        return None
    # the expansion point and the cells of the Lagrange coefficient on a dyadic grid of
    # the δ'-radius's scale (cell width 2^ℓ ≥ radius/2, points on multiples of 2^(ℓ−4)):
    # boxes whose δ'-ranges are alike share them (frame.coef_cache), and each cell is
    # narrower than the range, so its coefficient wraps less
    ell = math.floor(math.log2(max(0.5 * (hi0 - lo0), THIN_DELTA_REL * hi0)))
    q = math.ldexp(1.0, ell - 4)
    c = arb(round(float(dl.c.mid()) / q) * q)  # exact: an integer times a power of 2
    # the Lagrange point lies between c and δ'(τ): the range is taken with c in it
    rng = drng.union(c)
    if not ab.lower(rng) > 0:
        return None
    t = dl - c
    rho = arb(ab.upper(abs(t.range())))
    n = frame.n
    wcell = math.ldexp(1.0, ell)
    cells = range(math.floor(ab.lower(rng) / wcell), math.floor(ab.upper(rng) / wcell) + 1)

    def cached(key, make):
        hit = frame.coef_cache.get(key, frame)
        if hit is frame:
            hit = make()
            if len(frame.coef_cache) > COEF_CACHE_SIZE:
                frame.coef_cache.clear()
            frame.coef_cache[key] = hit
        return hit

    def conj(C):
        return frame.Tinv * C * frame.T

    def point(wq, N):  # T⁻¹C_jT, j = 0 … N, at the point c
        Cc = taylor_E(model, c, N, with_Q=wq)
        return None if Cc is None else [conj(C) for C in Cc]

    def cell(i, wq, N):  # T⁻¹C_NT over the cell [i·2^ℓ, (i + 1)·2^ℓ]
        if i < 1:
            return None
        C = taylor_E(model, ab.interval(i * wcell, (i + 1) * wcell), N, with_Q=wq)
        return None if C is None else conj(C[N])

    def lagrange(wq, N):  # T⁻¹C_NT over the range: the hull of its cells' coefficients
        CN = None
        for i in cells:
            Ci = cached(("cell", i, ell, N, wq), lambda i=i: cell(i, wq, N))
            if Ci is None:  # a cell reaches 0 or, for μ < 0, δ' = 1: the range itself
                C = taylor_E(model, rng, N, with_Q=wq)
                return None if C is None else conj(C[N])
            CN = Ci if CN is None else _hull_mat(CN, Ci)
        return CN

    def build_at(wq, N):
        Cc = cached(("pt", c.mid().man_exp(), N, wq), lambda: point(wq, N))  # exact key
        CN = lagrange(wq, N) if Cc is not None else None
        if Cc is None or CN is None:
            return None, 0.0, 0.0
        R = arb_mat(n, n)
        rp = [rho ** j for j in range(N + 1)]
        lag = trunc = 0.0  # the largest Lagrange term and sum of the degree 3 … N − 1 terms
        for r_ in range(n):
            for c_ in range(n):
                la = abs(CN[r_, c_]) * rp[N]
                tr = arb(0)
                for j in range(3, N):
                    tr += abs(Cc[j][r_, c_]) * rp[j]
                R[r_, c_] = arb(0, ab.upper(la + tr))
                lag, trunc = max(lag, ab.upper(la)), max(trunc, ab.upper(tr))
        return (Cc[0], Cc[1], Cc[2], t, R), lag, trunc

    def build(wq):
        if N is not None:
            return build_at(wq, N)[0]
        out, lag, trunc = build_at(wq, TM_TAYLOR_ORDER)
        if out is None or lag > LAG_FACTOR * trunc:
            hi, _, _ = build_at(wq, TM_TAYLOR_ORDER_HIGH)
            if hi is not None and (out is None or _max_abs(hi[4]) < _max_abs(out[4])):
                return hi
        return out

    if not with_Q:
        return build(False)
    full = build(True)
    if model.sgn > 0 or ab.upper(rng) < 1 - FLOW_SPLIT_NEAR_1 or ab.lower(rng) > 1:
        return full
    alt = build(False)
    LQ = _LQ_range(model, rng) if alt is not None else None
    if LQ is not None:
        LQ = frame.Tinv * LQ * frame.T
        R = alt[4]
        for r_ in range(n):
            for c_ in range(n):
                R[r_, c_] = arb(0, ab.upper(abs(R[r_, c_]) + abs(LQ[r_, c_])))
    if LQ is None:
        return full
    if full is None:
        return alt
    return full if _max_abs(full[4]) <= _max_abs(alt[4]) else alt


def _max_abs(M: arb_mat) -> float:
    """An upper bound of max |M_rc| over the entries of the ball matrix M."""
    return max(ab.upper(abs(M[r_, c_])) for r_ in range(M.nrows()) for c_ in range(M.ncols()))


def _tm_apply_E(model, Et, u: list) -> list:
    """w = (I + E)u for the Taylor model of E of :func:`_tm_E` and a vector u."""
    C0, C1, C2, t, R = Et
    n = len(u)
    t2 = t.sq()
    a0 = tm2.matvec(model.I + C0, u)
    a1 = tm2.matvec(C1, u)
    a2 = tm2.matvec(C2, u)
    ur = [ui.range() for ui in u]
    w = []
    for r_ in range(n):
        wi = a0[r_] + a1[r_] * t + a2[r_] * t2
        extra = arb(0)
        for c_ in range(n):
            extra += R[r_, c_] * ur[c_]
        wi.r = wi.r + extra
        w.append(wi)
    return w


def _small_state_log_upper(model, q: tm2.TM) -> arb | None:
    """For q ⊇ ‖y‖_P² over the box with q ≤ q̄ < 1: ln‖y‖_d ≤ ½ln q̄/β̄ (a ball whose upper
    end bounds it; ‖y‖_d < 1 there and ln‖y‖_d ≤ ln‖y‖_P/β̄ by the lemma on φ' ∈ [β, β̄]).
    None where q̄ is not in (0, 1)."""
    qu = ab.upper(q.range())
    if not 0 < qu < 1:
        return None
    return arb(qu).log() * arb(0.5) / model.beta_up


def _tm_final(model, frame: Frame, y: list):
    """The last step's output from ŷ = T⁻¹y_k (:func:`tm_theta_log`)."""
    q = tm2.quad_form(frame.P, y)
    Q = q.range()
    inv = (arb(1) / model.beta_up).union(arb(1) / model.beta)
    if Q > 0:
        return Q.log() * arb(0.5) * inv, q.weights()
    lu = _small_state_log_upper(model, q)
    return None if lu is None else (upper_only(ab.upper(lu)), q.weights())


def _tm_settled(frame: Frame, delta: tm2.TM, y: list, steps: int):
    """μ < 0, the state y (frame coordinates, a Taylor model) too small for its log-norm to
    be enclosed: where ‖y‖_P² ≤ q̄ < 1, ln‖y‖_d ≤ ½ln q̄/β̄ =: l̄, and δe^{μl̄} ≥ 1 for
    every δ of the box, the step from y is the settled one M_{δĥ}(r) = A_h − L_hA_hⁿ =
    I + E_0(δ) (Q_{nh}(r) = 0 once δr^μ ≥ 1; by homogeneity it does not depend on r):
    linear in y, no log-norm. Applied ``steps`` times (the condition checked before each),
    then the last step's output (:func:`_tm_final`); None where a check fails."""
    model = frame.model
    E0 = None
    dlo = arb(ab.lower(delta.range()))
    for _ in range(steps):
        lu = _small_state_log_upper(model, tm2.quad_form(frame.P, y))
        if lu is None or not dlo * (model.mu * lu).exp() >= 1:
            return None
        if E0 is None:
            E0 = _tm_E(frame, delta, with_Q=False)
            if E0 is None:
                return None
        y = _tm_apply_E(model, E0, y)
    return _tm_final(model, frame, y)


def _tm_applies(model) -> bool:
    """Whether :func:`tm_theta_log` can be used for the model (G_d diagonal, β and β̄
    proven)."""
    return bool(model.gd_diag) and model.beta is not None and model.beta_up is not None


def _settled_early(frame: Frame, delta: tm2.TM, logr: tm2.TM, m: int):
    """The small-δ argument in the middle of a trajectory: after a step with
    ln r_i ≤ U < 0 and effective δ_i = δe^{μ ln r_i} ≤ δ₁(m) (``frame.settle``, the
    δ₁ of :func:`small_delta_end` for the m steps still to come), each of those m steps
    starts from the unit sphere with an effective δ in (0, δ₀], where k = 1 is proven, so
    it strictly decreases the norm: ln r_k < ln r_i ≤ U < 0. Returns
    (upper_only(U), weights of ln r_i) or None where this does not apply."""
    thr = frame.settle.get(m)
    if thr is None or m < 1:
        return None
    U = ab.upper(logr.range())
    if not U < 0:
        return None
    e = logr.scale(frame.model.mu).exp()
    if e is None:
        return None
    if not ab.upper((delta * e).range()) <= thr:
        return None
    return upper_only(U), logr.weights()


def _settled_small(frame: Frame, delta: tm2.TM, y: list, m: int):
    """μ > 0, the state y (frame coordinates, a Taylor model) too small for its log-norm
    to be enclosed: where ‖y‖_P² ≤ q̄ < 1, ln‖y‖_d ≤ l̄ = ½ln q̄/β̄ < 0 and δe^{μl̄} ≤ δ₁(m)
    for every δ of the box, the m remaining steps decrease the norm
    (:func:`_settled_early`): upper_only(l̄). None otherwise."""
    model = frame.model
    thr = frame.settle.get(m)
    if thr is None or m < 1 or model.sgn < 0:
        return None
    q = tm2.quad_form(frame.P, y)
    lu = _small_state_log_upper(model, q)
    if lu is None:
        return None
    if not ab.upper(arb(ab.upper(delta.range())) * (model.mu * lu).exp()) <= thr:
        return None
    return upper_only(ab.upper(lu)), q.weights()


def _fail_weights(w: list) -> list[float]:
    """Per box dimension, the largest spread of a component of the state ``w``
    (:meth:`~homdisc_cli.verified.tm2.TM.weights`) relative to the size of the state (the
    Euclidean norm of its centre, ≈ its P-norm in the frame coordinates): where w's
    log-norm cannot be enclosed, the dimension to split. (Relative to each component's
    own centre, a component that passes near 0 while the state does not drew every split
    to the dimensions it varies in: on paper_si_ft, face x₃ = +1 at δ ≈ 0.304, chains of
    30 bisections down to δ-widths of 3e−10.)"""
    size = math.sqrt(sum(float(abs(x.c).mid()) ** 2 for x in w))
    a = 1.0 / max(size, _C.SCALE_FLOOR)
    out = None
    for x in w:
        wx = [a * t for t in x.weights()]
        out = wx if out is None else [max(p, q) for p, q in zip(out, wx, strict=True)]
    return out


def _or_tail(frame: Frame, box: Box, logr: tm2.TM | None, w: list, m: int, out):
    """``out`` (a result of :func:`tm_theta_log` or None) where it is decided, else the
    bound of the ratio table where that proves the box: the last m steps of the
    trajectory from ln r ∈ logr's range (0 before the first step) by the one-step ratio
    bounds (:func:`~homdisc_cli.verified.ratio.ratio_tail`), the first of them also
    bounded by the Taylor model w of its output from the unit vector (:func:`_w_bounds`).
    Returns (upper_only(U), weights) when U < 0, else ``out``."""
    if out is not None and _decided(out[0]):
        return out
    table = frame.ratio_table()
    if table is None:
        return out
    if logr is None:
        L = U = 0.0
    else:
        rng = logr.range()
        L, U = ab.lower(rng), ab.upper(rng)
    Ut = _ratio.ratio_tail(table, box.d[0], box.d[1], L, U, m, _w_bounds(frame, w))
    if Ut is None or not Ut < 0:
        return out
    wts = out[1] if out is not None else (frame.fail_weights or [1.0] * frame.n)
    return upper_only(Ut), wts


def _early_tail(frame: Frame, box: Box, logr: tm2.TM, m: int):
    """After a step whose log-norm is enclosed: the m remaining steps by the ratio table
    alone (:func:`~homdisc_cli.verified.ratio.ratio_tail` from the range of ln r_i), so
    that a box whose norm is already small enough is proven without enclosing them.
    Returns (upper_only(U), weights of ln r_i) when U < 0, else None."""
    table = frame.ratio_table()
    if table is None or m < 1:
        return None
    rng = logr.range()
    Ut = _ratio.ratio_tail(table, box.d[0], box.d[1], ab.lower(rng), ab.upper(rng), m)
    if Ut is None or not Ut < 0:
        return None
    return upper_only(Ut), logr.weights()


def _w_bounds(frame: Frame, w: list) -> tuple[float, float]:
    """Bounds (lower, upper; ∓inf where none) of ln‖w‖_d over the box for the Taylor
    model ŵ (frame coordinates) where its log-norm cannot be enclosed: the upper from
    ‖w‖_P² ≤ q̄ (the quadratic form's range), the lower from |aᵀŵ| ≤ ‖a‖_{P̂*}‖ŵ‖_P̂ with
    a = P̂ŵ_c (ŵ_c the centre; ‖a‖_{P̂*} = ‖ŵ_c‖_P̂), both by the lemma on φ' ∈ [β, β̄]."""
    model = frame.model
    lo, hi = -math.inf, math.inf
    qu = ab.upper(tm2.quad_form(frame.P, w).range())
    if 0 < qu < math.inf:
        hi = ab.upper(_ratio.lnd_of_lnp(model, arb(qu).log() * arb(0.5)))
    wc = arb_mat([[arb(x.c.mid())] for x in w])
    a = frame.P * wc
    na2 = (wc.transpose() * a)[0, 0]
    if na2 > 0:
        acc = w[0].scale(a[0, 0])
        for i in range(1, frame.n):
            acc = acc + w[i].scale(a[i, 0])
        f = abs(acc.range())
        fl = arb(ab.lower(f))
        if fl > 0:
            lnp = (fl.log() - na2.log() * arb(0.5))
            lo = ab.lower(_ratio.lnd_of_lnp(model, arb(ab.lower(lnp))))
    return lo, hi


def tm_theta_log(frame: Frame, box: Box, k: int):
    """The second-order Taylor-model enclosure of f(δ, p) = ln‖Θ_k(δ, v(p))v(p)‖_d over the
    box (the variables: δ and the face coordinates, normalized to [−1, 1]): the sphere
    map, each step w = (I + E(δ_i))u with δ_i = δe^{μ ln r_i}, the log-norm
    (:func:`_tm_lognorm`) and u = d(−s)w as Taylor models (:mod:`.tm2`), the remainders
    of u, w and s turned into noise terms after each operation (``frame.noise_terms``;
    :func:`~homdisc_cli.verified.tm2.absorb`); the result is ln r_{k−1} + ln‖w_k‖_d.
    Where the last log-norm fails: ln‖y_k‖_d ∈ ½ln q · hull(1/β̄, 1/β) from
    q = ‖y_k‖_P². Where an intermediate state is too small for its log-norm: for μ < 0
    the rest of the steps are the settled linear ones if that is proven
    (:func:`_tm_settled`), for μ > 0 the small-δ argument (:func:`_settled_small`).
    Returns (ball ⊇ f(box) or upper_only(U), per-dimension weights for the split) or
    None (an enclosure fails, then ``frame.fail_weights`` holds the weights of the state
    whose log-norm failed, if any; G_d not diagonal).

    Parameters
    ----------
    frame : Frame
        The frame coordinates and the model (G_d diagonal, β and β̄ proven).
    box : Box
        The box of δ (units of ĥ) × face coordinates.
    k : int
        Number of steps, k ≥ 1.

    Returns
    -------
    tuple or None
        (ball, weights): the arb ball; the list of n floats, one per dimension numbered
        as in :meth:`Box.halves` (from :meth:`~homdisc_cli.verified.tm2.TM.weights`).
    """
    model = frame.model
    n = frame.n
    frame.fail_weights = None
    frame.fail_step = None
    if not _tm_applies(model):
        return None
    m = n

    def var(a, b, j):
        c = 0.5 * (a + b)
        half = max(ab.upper(arb(b) - arb(c)), ab.upper(arb(c) - arb(a)))
        return tm2.TM.var(arb(c), arb(half), j, m)
    delta = var(box.d[0], box.d[1], 0)
    jf, sgn = box.face // 2, (1.0 if box.face % 2 == 0 else -1.0)
    x, col = [], 1
    for i in range(n):
        if i == jf:
            x.append(tm2.TM.const(arb(sgn), m))
        else:
            a, b = box.x[col - 1]
            x.append(var(a, b, col))
            col += 1
    rq = tm2.quad_form(frame.P, x).rsqrt()
    if rq is None:
        return None
    u = [xi * rq for xi in x]
    logr = None
    frame._nz = 0  # the next free noise term (tm2.absorb)
    noise = frame.noise_terms
    if noise:
        u, frame._nz = tm2.absorb(u, frame._nz)
    for i in range(k):
        if logr is None:
            dl = delta
        else:
            e = logr.scale(model.mu).exp()
            if e is None:
                return None
            dl = delta * e
        Et = _tm_E(frame, dl)
        if Et is None:
            return None
        w = _tm_apply_E(model, Et, u)
        if noise:
            w, frame._nz = tm2.absorb(w, frame._nz)
        if i == k - 1:
            # ln‖y_k‖_d = ln r_{k−1} + ln‖w‖_d (homogeneity: w is the step from the unit
            # vector u): the two models share their noise terms, and no dilation by
            # r_{k−1} multiplies w's errors; where w's log-norm fails, ‖w‖_P bounds
            # ln‖w‖_d (:func:`_tm_final`) and ln r_{k−1} is added (the same identity:
            # no dilation of w either), else ‖y_k‖_P with y_k = d(ln r_{k−1})w
            s = _tm_lognorm(frame, w)
            if s is not None:
                tot = s if logr is None else logr + s
                out = tot.range(), tot.weights()
                return out if _decided(out[0]) else _or_tail(frame, box, logr, w, 1, out)
            frame.fail_weights = _fail_weights(w)
            fin = _tm_final(model, frame, w)
            if fin is not None and logr is not None:
                L, wts = fin
                if is_upper_only(L):
                    L = upper_only(ab.upper(arb(ab.upper(L)) + logr.range()))
                else:
                    L = L + logr.range()
                wl = logr.weights()
                fin = L, [a + b for a, b in zip(wts, wl, strict=True)]
            if fin is None and logr is not None:
                y = _tm_dil(frame, logr, w)
                fin = None if y is None else _tm_final(model, frame, y)
            return _or_tail(frame, box, logr, w, 1, fin)
        s = _tm_lognorm(frame, w)
        if s is None:
            frame.fail_weights = _fail_weights(w)
            frame.fail_step = i
            y = w if logr is None else _tm_dil(frame, logr, w)
            if y is None:
                out = None
            elif model.sgn > 0:
                out = _settled_small(frame, delta, y, k - 1 - i)
            else:
                out = _tm_settled(frame, delta, y, k - 1 - i)
            return _or_tail(frame, box, logr, w, k - i, out)
        if noise:
            (s,), frame._nz = tm2.absorb([s], frame._nz)
        u = _tm_dil(frame, -s, w)
        if u is None:
            return None
        if noise:
            u, frame._nz = tm2.absorb(u, frame._nz)
        logr = s if logr is None else logr + s
        early = _settled_early(frame, delta, logr, k - 1 - i)
        if early is not None:
            return early
        if EARLY_TAIL:
            early = _early_tail(frame, box, logr, k - 1 - i)
            if early is not None:
                return early
    raise AssertionError("unreachable")
