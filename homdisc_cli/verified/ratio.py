"""Proven bounds of the one-step ratio over the unit sphere, as a table in δ' (no I/O).

For the one-step map of the consistent closed loop from a unit vector u (‖u‖_d = ‖u‖_P = 1)
with the effective δ' (units of ĥ), w = M_{δ'ĥ}(1)u = (I + E(δ'))u, this module proves

    ρ_(δ') ≤ ‖w‖_d ≤ ρ̄(δ')   for every u of the unit sphere,

from c²P ⪯ MᵀPM ⪯ m²P (c², m² proven by ball Cholesky on a piece of δ') and the lemma of
:mod:`.kstar` (ln‖w‖_d = ln‖w‖_P / θ for some θ ∈ [β, β̄]). On pieces inside (0, δ₀], where
the k = 1 condition is proven, ρ̄ ≤ 1 as well.

By homogeneity a step from y with ln‖y‖_d = l is the step of a unit vector with
δ' = δe^{μl}, so ln‖y_{+}‖_d ∈ l + [ln ρ_(δe^{μl}), ln ρ̄(δe^{μl})]. :func:`ratio_tail`
follows an interval of l through the remaining steps of a trajectory with this 1-D
recursion (the interval cut into pieces, each piece's δ'-range covered by cells of the
table): where the Taylor models of a box cannot enclose a small, spread state any more,
its norm is often already small enough that the rest of the trajectory is decided by the
ratio bounds alone.

The table's cells are 2^e·[1 + j/RATIO_CELLS, 1 + (j + 1)/RATIO_CELLS] (exact doubles); a
cell's bounds depend only on the cell, so a cache (one per process) changes no verdict.
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb

from ..core import constants as _C
from . import arb as ab

#: cells per octave of δ' in the ratio table (relative cell width 1/RATIO_CELLS): E
#: varies over a cell by about |E'|·width, and the bound of MᵀPM from a ball E loses
#: about that much (paper_si_ft at δ' = 0.5: ln ρ̄ ≤ 0.82, 0.44, 0.28, 0.24 with 32, 128,
#: 512, 2048 cells; a cell costs about 1 ms)
RATIO_CELLS = 512
#: the table covers δ' ∈ [2^RATIO_EMIN, 2^RATIO_EMAX]; below it the bound of the cell
#: (0, 2^RATIO_EMIN] (inside (0, δ₀]: ρ̄ ≤ 1), above it nothing
RATIO_EMIN = -30
RATIO_EMAX = 12
#: the table's cells start at δ₀·2^−RATIO_BELOW_D0 where k = 1 is proven on (0, δ₀]
RATIO_BELOW_D0 = 2
#: pieces of the interval of l in one step of :func:`ratio_tail` at most (in the last step
#: a piece whose bound is not below 0 is bisected, down to the width of a cell)
RATIO_TAIL_PIECES = 16
#: the last step's pieces are bisected until their bound is below −RATIO_TAIL_AIM (or a
#: cell wide): a bound just below 0 proves a box but reports no margin
RATIO_TAIL_AIM = 1e-3
#: at most this many pieces are evaluated in one step (bisection stops there)
RATIO_TAIL_EVALS = 64
#: cells computed together (and their extremes kept) in the ratio table
RATIO_BLOCK = 16
#: the factors of the float estimate tried for a proven c² (lower) and m² (upper)
_LOWER_FACTORS = (0.999, 0.99, 0.9, 0.5, 0.1)
_UPPER_FACTORS = (1.001, 1.01, 1.1, 1.5, 3.0)
#: relative slacks over the float estimate tried for the proven bound of :func:`sup_lnd`
_SUP_SLACKS = (1e-9, 1e-6, 1e-3, 1e-2, 5e-2)
#: float bisection steps of that estimate, over [s̄ − _SUP_SPAN, s̄]
_SUP_BISECT = 24
_SUP_SPAN = 8.0
#: float estimates are rounded to this many significant bits before they are tried
_SUP_GRID = 24


def _snap(x: float, up: bool) -> float:
    """x rounded to 24 significant bits (up or down): a float estimate that differs in
    its last bits between machines gives the same trial value."""
    if x == 0 or not math.isfinite(x):
        return x
    m, e = math.frexp(x)
    m = (math.ceil if up else math.floor)(math.ldexp(m, _SUP_GRID))
    return math.ldexp(m, e - _SUP_GRID)


def sq_bounds(S, P, Pm, upper: bool = True) -> tuple[float | None, float | None]:
    """Proven (c², m²) with c²P ⪯ S ⪯ m²P for an enclosure S of MᵀPM, tried at the float
    estimates of the extreme eigenvalues of P⁻¹S times a few factors.

    Parameters
    ----------
    S : arb_mat
        An enclosure of MᵀPM (symmetric, the coordinates of P).
    P : arb_mat
        The weight (symmetric positive definite).
    Pm : ndarray
        The midpoint of P.
    upper : bool, optional
        Also prove m² (default); False: m² is None.

    Returns
    -------
    tuple
        (c², m²) as floats, each None where its proof fails (c² also where the estimate
        is ≤ 0).
    """
    m = ab.mid(S)
    ev = np.linalg.eigvals(np.linalg.solve(Pm, 0.5 * (m + m.T))).real
    lo = hi = None
    lam = float(np.min(ev))
    for f in _LOWER_FACTORS:
        c2 = _snap(lam * f, up=False)
        if c2 > 0 and ab.is_pd(S - P * arb(c2)):
            lo = c2
            break
    lam = max(float(np.max(ev)), 0.0)
    for f in _UPPER_FACTORS if upper else ():
        m2 = _snap(lam * f + _C.SCALE_FLOOR, up=True)
        if ab.is_pd(P * arb(m2) - S):
            hi = m2
            break
    return lo, hi


def ratio_sq_bounds(model, P, Pm, a: float, b: float, pre: bool,
                    upper: bool = True) -> tuple[float | None, float | None]:
    """Proven (c², m²) with c²P ⪯ MᵀPM ⪯ m²P for M = M_{δ'ĥ}(1), every δ' ∈ [a, b]
    (each None where its proof fails). Inside the scaled-series range MᵀPM = P − δ'ĥD(δ')
    (ArbModel.D_series) with λ_lo P ⪯ D ⪯ λ_hi P proven; above it MᵀPM = P − Δ from the
    direct form (:func:`~homdisc_cli.verified.cover.delta_direct`), bounded by
    :func:`sq_bounds`.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    P, Pm : arb_mat, ndarray
        The weight in the coordinates of ``pre`` (ArbModel.Phat if ``pre``, else P) and
        its midpoint.
    a, b : float
        The piece of δ' (units of ĥ), 0 ≤ a < b (the direct form needs a > 0).
    pre : bool
        Whether the enclosures are in the congruence coordinates of ArbModel.
    upper : bool, optional
        Also prove m² (default); False: m² is None.

    Returns
    -------
    tuple
        (c², m²) as floats (c² > 0 a lower, m² an upper bound) or None each.
    """
    if model.series is not None and b <= model.series_delta:
        D = model.D_series(a, b, precond=pre)
        if D is None or not ab.finite(D):
            return None, None
        m = ab.mid(D)
        ev = np.linalg.eigvals(np.linalg.solve(Pm, 0.5 * (m + m.T))).real
        lo, hi = None, None
        for f in _UPPER_FACTORS:  # D ⪯ ΛP: MᵀPM ⪰ (1 − δ'ĥΛ)P
            lam = max(float(np.max(ev)), 0.0) * f + ab.SLACK_LADDER[0]
            if ab.is_pd(P * arb(lam) - D):
                c2 = arb(1) - arb(b) * model.hhat * arb(lam)
                lo = ab.lower(c2) if c2 > 0 else None
                break
        for f in _LOWER_FACTORS if upper else ():  # D ⪰ λP: MᵀPM ⪯ (1 − δ'ĥλ)P
            lam = float(np.min(ev))
            lam = (lam * f if lam > 0 else lam / f) - ab.SLACK_LADDER[0]
            if ab.is_pd(D - P * arb(lam)):
                hi = ab.upper(arb(1) - arb(a if lam > 0 else b) * model.hhat * arb(lam))
                break
        return lo, hi
    if not a > 0:
        return None, None
    from .cover import delta_direct

    S0 = delta_direct(model, a, b, precond=pre)
    if S0 is None or not ab.finite(S0):
        return None, None
    lo, hi = sq_bounds(P - S0, P, Pm, upper)  # P − Δ = MᵀPM in the coordinates of pre
    return lo, hi


def _E0_cell(model, a: float, b: float):
    """E_0 = (A_h − I) − L_hA_hⁿ (the flow term left out) over δ ∈ [a, b], to first order:
    E_0(c) + E_0'([a, b])·([a, b] − c), c the midpoint; None where a coefficient fails."""
    from .kstar import taylor_E

    rng = ab.interval(a, b)
    c = arb(0.5 * (a + b))
    C0 = taylor_E(model, c, 0, with_Q=False)
    C1 = taylor_E(model, rng, 1, with_Q=False)
    if C0 is None or C1 is None:
        return None
    return C0[0] + C1[1] * (rng - c)


def cell_E(model, a: float, b: float):
    """E(δ') = M_{δ'ĥ}(1) − I over the cell [a, b] for the ratio table: the Taylor model
    of order TAYLOR_ORDER about the midpoint
    (:func:`~homdisc_cli.verified.kstar.E_dE_taylor`); for μ < 0 and cells near or
    across δ' = 1, where E is not analytic at 1, also E_0 over the cell (first order from
    its coefficients over the cell) plus the range of the flow term L_hQ
    (:func:`~homdisc_cli.verified.kstar._LQ_range`), the narrower of the two; else the
    direct form.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data.
    a, b : float
        The cell of δ' (units of ĥ), 0 < a < b.

    Returns
    -------
    arb_mat or None
        n × n (original coordinates), containing E(δ') for every δ' of the cell; None
        where every form fails.
    """
    from .kstar import (
        FLOW_SPLIT_NEAR_1,
        TAYLOR_ORDER,
        E_dE_taylor,
        E_enclosure,
        _LQ_range,
    )

    rng = ab.interval(a, b)
    ed = E_dE_taylor(model, rng, N=TAYLOR_ORDER)
    E = ed[0] if ed is not None and ab.finite(ed[0]) else None
    if model.sgn < 0 and a <= 1 and b >= 1 - FLOW_SPLIT_NEAR_1:
        E0 = _E0_cell(model, a, b)
        LQ = _LQ_range(model, rng)
        if E0 is not None and LQ is not None:
            E2 = E0 + LQ
            if ab.finite(E2) and (E is None or ab.rad(E2).max() < ab.rad(E).max()):
                E = E2
    if E is None:
        E = E_enclosure(model, a, b)
    return E if E is not None and ab.finite(E) else None


def sup_lnd(model, E, s_hi: float) -> float:
    """An upper bound s of ln max ‖(I + E)u‖_d over the unit sphere ‖u‖_P = 1 (every
    matrix of the ball E): proven P − Mᵀd(−s)ᵀPd(−s)M ⪰ 0 for M = I + E, so
    ‖d(−s)Mu‖_P ≤ ‖u‖_P = 1 and ‖Mu‖_d ≤ e^s (t ↦ ‖d(−t)w‖_P decreases). Tried at the
    float root of λ_max(P⁻¹Mᵀd(−s)ᵀPd(−s)M) = 1 for the midpoint M plus a few slacks; no
    loss from the lemma on φ' ∈ [β, β̄], which the P-norm bound has.

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (G_d diagonal).
    E : arb_mat
        A ball of E (original coordinates).
    s_hi : float
        A bound known otherwise (returned where no better one is proven).

    Returns
    -------
    float
    """
    if not model.gd_diag or not math.isfinite(s_hi):
        return s_hi
    n = model.n
    Pm = ab.mid(model.P)
    Mm = np.eye(n) + ab.mid(E)
    g = np.array([float(x.mid()) if hasattr(x, "mid") else float(x) for x in model.gd_eigs])
    Lc = np.linalg.cholesky(0.5 * (Pm + Pm.T))
    Li = np.linalg.inv(Lc)

    def lam(t):
        Dm = np.exp(-t * g)[:, None] * Mm
        X = Li @ (Dm.T @ Pm @ Dm) @ Li.T
        return float(np.max(np.linalg.eigvalsh(0.5 * (X + X.T))))

    a, b = s_hi - _SUP_SPAN, s_hi
    if lam(a) <= 1.0:
        s_est = a
    else:
        for _ in range(_SUP_BISECT):
            c = 0.5 * (a + b)
            a, b = (c, b) if lam(c) > 1.0 else (a, c)
        s_est = b
    # on a coarse grid: the float estimate may differ in its last bits between machines,
    # the proven bound (and so a verdict) should not
    s_est = _snap(s_est, up=True)
    pre = bool(model.precond)
    P = model.Phat if pre else model.P
    M = model.I + E
    if pre:
        M = model.Tinv * M * model.T
    for slack in _SUP_SLACKS:
        t = s_est + slack * (1.0 + abs(s_est))
        if t >= s_hi:
            break
        D = model.dil(arb(-t))
        if pre:
            D = model.Tinv * D * model.T
        DM = D * M
        if ab.is_pd(P - DM.transpose() * P * DM):
            return t
    return s_hi


def lnd_of_lnp(model, lnp: arb) -> arb:
    """ln‖w‖_d for every w with ln‖w‖_P in the ball ``lnp``: lnp · hull(1/β̄, 1/β)
    (ln‖w‖_d = ln‖w‖_P / θ for some θ ∈ [β, β̄], the lemma of :mod:`.kstar`).

    Parameters
    ----------
    model : ArbModel
        The design (its proven β, β̄).
    lnp : arb
        A ball of ln‖w‖_P.

    Returns
    -------
    arb
    """
    return lnp * (arb(1) / model.beta_up).union(arb(1) / model.beta)


class RatioTable:
    """Proven bounds [ln ρ_, ln ρ̄] of the one-step ratio on cells of δ' (module
    docstring), computed a block of RATIO_BLOCK cells at a time when first asked for and
    kept, with each block's extremes (so a query over many cells reads blocks).

    Parameters
    ----------
    model : ArbModel
        The design's exact-ball data (β, β̄ proven).
    d0 : float, optional
        k = 1 is proven on (0, d0]: ρ̄ ≤ 1 on cells inside it.
    c : float, optional
        A proven lower bound of the one-step ratio on (0, d0] (used for the bottom cell).
    """

    def __init__(self, model, d0: float | None = None, c: float | None = None):
        self.model = model
        self.d0 = float(d0) if d0 else 0.0
        self.c = c
        self.pre = bool(model.precond)
        self.P = model.Phat if self.pre else model.P
        self.Pm = ab.mid(self.P)
        # block ↦ (its cells' lower bounds of ln ρ_, upper bounds of ln ρ̄, min, max)
        self.blocks: dict[int, tuple[list, list, float, float]] = {}
        self.settled_cells: dict[int, float] = {}  # cell g of δ ↦ bound of ln‖I + E_0‖_P
        self.bottom = math.ldexp(1.0, RATIO_EMIN)
        # where the cells start (below: the bounds of k = 1 on (0, δ₀])
        self.floor = max(self.bottom, math.ldexp(self.d0, -RATIO_BELOW_D0))

    @staticmethod
    def index(x: float) -> int:
        """The cell g = e·RATIO_CELLS + j that holds x: x ∈ edges(g).

        Parameters
        ----------
        x : float
            A δ' > 0.

        Returns
        -------
        int
        """
        m, ex = math.frexp(x)  # x = m·2^ex, m ∈ [0.5, 1): exact
        j = min(int((2.0 * m - 1.0) * RATIO_CELLS), RATIO_CELLS - 1)
        return (ex - 1) * RATIO_CELLS + j

    @staticmethod
    def edges(g: int) -> tuple[float, float]:
        """The ends 2^e(1 + j/C), 2^e(1 + (j+1)/C) of cell g = e·C + j (exact doubles).

        Parameters
        ----------
        g : int
            The cell.

        Returns
        -------
        tuple of float
        """
        e, j = divmod(g, RATIO_CELLS)
        return (math.ldexp(1.0 + j / RATIO_CELLS, e), math.ldexp(1.0 + (j + 1) / RATIO_CELLS, e))

    def _block(self, blk: int) -> tuple[list, list, float, float]:
        got = self.blocks.get(blk)
        if got is None:
            lo, hi = [], []
            for g in range(blk * RATIO_BLOCK, (blk + 1) * RATIO_BLOCK):
                x, y = self._bounds(*self.edges(g))
                lo.append(x)
                hi.append(y)
            got = self.blocks[blk] = (lo, hi, min(lo), max(hi))
        return got

    def cell(self, g: int) -> tuple[float, float]:
        """Bounds of the one-step ln ratio on cell g.

        Parameters
        ----------
        g : int
            The cell.

        Returns
        -------
        tuple of float
            (lower of ln ρ_, upper of ln ρ̄); −inf / +inf where not proven.
        """
        blk, j = divmod(g, RATIO_BLOCK)
        lo, hi, _, _ = self._block(blk)
        return lo[j], hi[j]

    def _bounds(self, a: float, b: float) -> tuple[float, float]:
        E = cell_E(self.model, a, b)
        if E is None:
            return -math.inf, math.inf
        S = self.P - self.model.Delta_from_E(E, self.pre)  # MᵀPM
        c2, m2 = sq_bounds(S, self.P, self.Pm)
        lo = -math.inf
        hi = math.inf
        if c2 is not None and c2 > 0:
            lo = ab.lower(lnd_of_lnp(self.model, arb(c2).log() * arb(0.5)))
        if m2 is not None and m2 > 0:
            hi = ab.upper(lnd_of_lnp(self.model, arb(m2).log() * arb(0.5)))
            hi = sup_lnd(self.model, E, hi)
        if b <= self.d0:
            hi = min(hi, 0.0)
        return lo, hi

    def settled(self, lo: float, hi: float) -> float:
        """An upper bound of ln‖I + E_0(δ)‖_P (P-induced) over δ ∈ [lo, hi], lo > 0: the
        settled step of μ < 0 (for δr^μ ≥ 1 the step from any y with ‖y‖_d = r is
        y ↦ (I + E_0(δ))y, E_0 = (A_h − I) − L_hA_hⁿ, whatever r); the largest over the
        cells of δ that cover the range, each from E_0 to first order over the cell.

        Parameters
        ----------
        lo, hi : float
            The range of δ (units of ĥ), 0 < lo ≤ hi.

        Returns
        -------
        float
            +inf where it is not proven.
        """
        if not (lo > 0 and hi < math.ldexp(1.0, RATIO_EMAX)):
            return math.inf
        U = -math.inf
        for g in range(self.index(lo), self.index(hi) + 1):
            got = self.settled_cells.get(g)
            if got is None:
                got = self.settled_cells[g] = self._settled_cell(*self.edges(g))
            U = max(U, got)
            if U == math.inf:
                break
        return U

    def _settled_cell(self, a: float, b: float) -> float:
        E0 = _E0_cell(self.model, a, b)
        if E0 is None or not ab.finite(E0):
            return math.inf
        S = self.P - self.model.Delta_from_E(E0, self.pre)
        _, m2 = sq_bounds(S, self.P, self.Pm)
        return math.inf if m2 is None else ab.upper(arb(m2).log() * arb(0.5))

    def bounds(self, lo: float, hi: float) -> tuple[float, float]:
        """Bounds of the one-step ln ratio over δ' ∈ [lo, hi]: the extremes over the cells
        that cover it.

        Parameters
        ----------
        lo, hi : float
            The range of δ', 0 ≤ lo ≤ hi.

        Returns
        -------
        tuple of float
            (lower of ln ρ_, upper of ln ρ̄); (−inf, +inf) where a part is not covered.
        """
        if not (hi < math.ldexp(1.0, RATIO_EMAX) and lo >= 0):
            return -math.inf, math.inf
        L, U = math.inf, -math.inf
        # below δ₀·2^−RATIO_BELOW_D0 (and below the table's bottom cell): ρ̄ ≤ 1 from
        # k = 1 proven on (0, δ₀], ρ_ ≥ c if known; no cells computed there (for μ > 0
        # the ranges reach far down, and the cells of an octave cost about a second)
        floor = self.floor
        if lo < floor:
            if floor > self.d0:
                return -math.inf, math.inf
            L = math.log(self.c) if self.c else -math.inf
            U = 0.0
            if hi <= floor:
                return L, U
            lo = floor
        g, g1 = self.index(lo), self.index(hi)
        b0, j0 = divmod(g, RATIO_BLOCK)
        b1, j1 = divmod(g1, RATIO_BLOCK)
        for blk in range(b0, b1 + 1):
            los, his, bl, bh = self._block(blk)
            if blk == b0 or blk == b1:  # a part of the block
                a_ = j0 if blk == b0 else 0
                z_ = j1 + 1 if blk == b1 else RATIO_BLOCK
                bl, bh = min(los[a_:z_]), max(his[a_:z_])
            L, U = min(L, bl), max(U, bh)
            if U == math.inf:
                break
        return L, U


def _delta_range(mu: arb, dlo: arb, dhi: arb, l0: float, l1: float) -> tuple[float, float]:
    """The range of δe^{μl} over δ ∈ [dlo, dhi], l ∈ [l0, l1] (outward)."""
    x0 = (mu * arb(l0)).exp()
    x1 = (mu * arb(l1)).exp()
    lo = min(ab.lower(dlo * x0), ab.lower(dlo * x1))
    hi = max(ab.upper(dhi * x0), ab.upper(dhi * x1))
    return max(lo, 0.0), hi


def ratio_tail(table: RatioTable, dlo: float, dhi: float, L: float, U: float, m: int,
               first: tuple[float, float] | None = None) -> float | None:
    """An upper bound of ln‖y_m‖_d after m more steps of the closed loop from any y_0 with
    ln‖y_0‖_d ∈ [L, U], for every δ ∈ [dlo, dhi] (module docstring). ``first``: bounds
    (lower, upper; ±inf where unknown) of ln‖w‖_d for the first step's output w from the
    unit vector, known otherwise; where tighter they replace the table's. None where the
    table does not cover a δ' reached and nothing else bounds the step.

    Parameters
    ----------
    table : RatioTable
        The ratio table of the design.
    dlo, dhi : float
        The δ-range (units of ĥ).
    L, U : float
        The range of ln‖y_0‖_d (L may be −inf for μ > 0).
    m : int
        Steps, m ≥ 1.
    first : tuple of float, optional
        The other bounds of the first step's ln ratio.

    Returns
    -------
    float or None
    """
    model = table.model
    mu = model.mu
    mu_f = float(model.mu_f)
    d_lo, d_hi = arb(dlo), arb(dhi)
    width = math.log1p(1.0 / RATIO_CELLS) / (abs(mu_f) or 1.0)
    for step in range(m):
        last = step == m - 1
        fl, fu = first if (step == 0 and first is not None) else (-math.inf, math.inf)
        newL, newU = _table_step(table, mu, mu_f, d_lo, d_hi, L, U, width, last)
        newU = min(newU, ab.upper(arb(U) + arb(fu)) if math.isfinite(U + fu) else math.inf)
        if not last and math.isfinite(L + fl):
            newL = max(newL, ab.lower(arb(L) + arb(fl)))
        if not math.isfinite(newU):
            return None
        L, U = newL, newU
    return U


def _table_step(table, mu, mu_f, d_lo, d_hi, L, U, width, last):
    """(lower, upper) of ln‖y_+‖_d for one step from ln‖y‖_d ∈ [L, U] by the table
    (−inf / +inf where it does not bound it): the interval cut into pieces, each bounded
    by l_1 + ln ρ̄ and l_0 + ln ρ_ over the cells of its δ'-range."""
    if not math.isfinite(U) or L > U:
        return -math.inf, math.inf
    settled_up = -math.inf
    if L == -math.inf and mu_f < 0:
        # μ < 0: for l ≤ l_c = ln δ_lo/|μ| (≤ 0) every δ of the box has δe^{μl} ≥ 1, the
        # step is the settled linear one, and ln‖y‖_P ≤ βl (l ≤ 0), so
        # ln‖y₊‖_P ≤ ln‖I + E_0(δ)‖_P + βl: one piece for all of (−∞, min(l_c, U)]
        dlo = float(d_lo.mid())
        lc = min(ab.lower(d_lo.log() / abs(mu)), 0.0)
        top = min(lc, U)
        lnm = table.settled(dlo, float(d_hi.mid()))
        if not math.isfinite(lnm):
            return -math.inf, math.inf
        beta_lo = arb(ab.lower(table.model.beta))
        x = arb(ab.upper(arb(lnm) + beta_lo * arb(top)))
        settled_up = ab.upper(lnd_of_lnp(table.model, x))
        if U <= lc:
            return -math.inf, settled_up
        L = lc
    lo_edge = L
    if L == -math.inf:  # μ > 0: δ' → 0; one piece down to the table's bottom cell
        lo_edge = min(U, (math.log(table.floor) - math.log(float(d_hi.mid()))) / mu_f)
    npieces = max(1, min(RATIO_TAIL_PIECES, math.ceil((U - lo_edge) / width)))
    edges = [lo_edge + (U - lo_edge) * i / npieces for i in range(npieces + 1)]
    edges[0], edges[-1] = lo_edge, U
    pieces = list(zip(edges, edges[1:], strict=False))
    if L == -math.inf:
        pieces.insert(0, (-math.inf, lo_edge))
    newL, newU = (-math.inf if settled_up > -math.inf else math.inf), settled_up
    stack = pieces[::-1]
    evals = 0
    while stack:
        l0, l1 = stack.pop()
        if l0 == -math.inf:
            xa, xb = 0.0, ab.upper(d_hi * (mu * arb(l1)).exp())
        else:
            xa, xb = _delta_range(mu, d_lo, d_hi, l0, l1)
        rl, rh = table.bounds(xa, xb)
        if rh == math.inf:
            return -math.inf, math.inf
        up = ab.upper(arb(l1) + arb(rh))  # l + ln ratio ≤ l_1 + ln ρ̄
        evals += 1
        if (last and up >= -RATIO_TAIL_AIM and l0 > -math.inf and l1 - l0 > width
                and evals < RATIO_TAIL_EVALS):
            # the last step has to be below 0: a piece that is not (or only just, which
            # would leave no margin) is bisected, down to the width of a cell
            c = 0.5 * (l0 + l1)
            stack += [(c, l1), (l0, c)]
            continue
        newU = max(newU, up)
        if not last:
            newL = min(newL, -math.inf if l0 == -math.inf or rl == -math.inf
                       else ab.lower(arb(l0) + arb(rl)))
    return newL, newU
