"""The numbers the generated C code bakes in, read from the Python reference objects.

Nothing here re-derives the math: every table is read from (or is the same one-line
product of) attributes of :class:`~homdisc_cli.core.dilation.Dilation`,
:class:`~homdisc_cli.core.flow.Flow` and :class:`~homdisc_cli.schemes.sampling.Sampler`,
in the form in
which their single-state fast paths (``Dilation.lognorm1_z``, ``Sampler.consistent_u1``,
``Sampler._block_quad1``) use them, so that the C code can repeat the same floating-point
operations in the same order (see :mod:`homdisc_cli.export.codegen`).

A few values are private attributes of the reference objects; each is read by one small
accessor below (``_quadrature_tables``, ``_quad_switch``) so that a change of the core's
internals has to be followed in one place only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core import constants
from ..core import constants as _C
from ..core.flow import QUAD_DELTA_SINGLE
from ..errors import DesignError

__all__ = ["BlockTables", "block_tables", "plant_tables", "PlantTables", "SINGLE_QUAD_DELTA",
           "newton_constants"]

#: |Im k|·τ below this: a real mode (its cos and sin are 1 and the angle to rounding)
REAL_MODE_TOL = 1e-17
#: single precision: the quadrature form is used up to δ_eff = SINGLE_QUAD_DELTA (instead of
#: the Sampler's double-precision switch), because the direct formula loses κ·eps_float with
#: κ ~ δ_eff^-(n-1); the nodes are chosen for a truncation error ≤ 1e-8 there
#: (ClosedLoopQuadrature.single_precision). The one constant lives in flow.py.
SINGLE_QUAD_DELTA = QUAD_DELTA_SINGLE


@dataclass
class BlockTables:
    """Everything the C code of one single-input block needs (all plain Python values)."""

    n: int
    offset: int  # first state of the block in x (0-based)
    index: int  # input index of the block (0-based)
    mu: float
    rho: float
    h: float
    tau: float  # n h
    # ---- homogeneous norm (Dilation.lognorm1_z)
    v_identity: bool
    V: list  # n×n (G_d = V Λ V⁻¹)
    Vinv: list
    lam: list  # Λ
    pairs: list  # (i, j, w_ij H_ij, w_ij H'_ij, λ_i + λ_j), i ≤ j
    P: list
    alpha: float
    beta: float
    # ---- explicit scheme: u(x) = K0 x + e^{(1+μ)s} K y
    K: list
    K0: list
    # ---- consistent scheme, direct formula (Sampler.consistent_u1)
    a: list = field(default_factory=list)  # e_nᵀW_h⁻¹ V
    Mc: list = field(default_factory=list)  # V⁻¹ left (complex)
    R: list = field(default_factory=list)  # right V (complex)
    k: list = field(default_factory=list)  # −iω (complex)
    wl: list = field(default_factory=list)  # e_nᵀW_h⁻¹A_hⁿ
    taylor_limit: float = 0.0  # Flow.taylor_limit (0: no Taylor form)
    taylor_az: list = field(default_factory=list)  # Flow.Atilde_z
    lam_max: float = 0.0
    cond_coordinates: float | None = None  # Design.coordinates_condition
    hnorm_range: list | None = None  # Design.conditioned_hnorm_range()
    log_coef: float = 0.0  # ln(|μ| ρ τ)
    rho_mu: float = 0.0  # ρ μ
    # ---- consistent scheme, quadrature form (Sampler._block_quad1)
    has_quad: bool = False
    quad_delta: float | None = None
    mus_switch: float = 0.0  # quadrature where μ s ≤ mus_switch
    mus_switch_single: float = 0.0  # the same for single precision (SINGLE_QUAD_DELTA)
    tq: list = field(default_factory=list)  # nodes t_j
    lq: list = field(default_factory=list)  # ln(|μ| ρ t_j)
    gq: list = field(default_factory=list)  # weights of the last row
    crow: list = field(default_factory=list)  # K·left_k ⊗ right_k (complex n×n)
    #: real form of Re Σ_k e^{k ŝ} crow_k·y: (kr, ki, a, b) with Re(e^{kŝ}(a + ib)·y);
    #: a conjugate pair (k, k̄) is one mode with a, b doubled, ki = 0 a real mode
    modes: list = field(default_factory=list)

    @property
    def npairs(self) -> int:
        return len(self.pairs)


@dataclass
class PlantTables:
    n: int
    m: int
    h: float
    name: str
    blocks: list[BlockTables]
    multi: bool
    reference: object = None  # the Design or MultiDesign the tables were read from


def newton_constants() -> dict:
    """The constants of the core's Newton iteration for ln‖x‖_d (``Dilation.lognorm1_z``):
    tol (stop when a step is below tol·(1 + |s|)), accept (a Newton step below
    accept·(1 + |s|) is the last), maxiter, pad (relative widening of the Theorem 1
    bracket), read from :mod:`homdisc_cli.core.constants` (the values the Python core uses)."""

    return {
        "tol": float(constants.NEWTON_TOL),
        "accept": float(constants.NEWTON_ACCEPT),
        "maxiter": int(constants.NEWTON_MAXITER),
        "pad": float(constants.BRACKET_PAD),
    }


def _quadrature_tables(sampler):
    """(t_j, W_j, K·left) of the quadrature form of ũ_h, or None when the sampler has none
    (reads the private ``Sampler._quad``: nodes t_j = hσ_j, weights ⊗ W_1⁻¹e^{(n−σ_j)A}B,
    and the complex row K·left of the rotation form)."""
    if not hasattr(sampler, "_quad"):
        raise DesignError(
            "export: the Sampler has no quadrature tables where the exporter reads them "
            "(homdisc_cli/export/tables.py, _quadrature_tables must follow the core)"
        )
    q = sampler._quad
    if q is None:  # no quadrature form for this design (outside Assumption 1, K0 != 0)
        return None
    tj, Gw, Kl = q
    return np.asarray(tj, dtype=float), np.asarray(Gw, dtype=float), np.asarray(Kl)


def _quad_switch(sampler) -> float:
    """μ·s at and below which the sampler uses the quadrature form (private
    ``Sampler._mus_switch``; else recomputed from the public ``quad_delta``)."""
    v = getattr(sampler, "_mus_switch", None)
    if v is not None:
        return float(v)
    d = sampler.design
    return math.log(sampler.quad_delta / (abs(d.mu) * d.rho * sampler.tau))


def _real_modes(k, crow, tau: float) -> list:
    """Group the rotation modes e^{k_j ŝ} crow_j of the quadrature form into real modes:
    a conjugate pair (k, k̄ with crow conjugate) gives 2 Re(e^{kŝ} crow·y), one cos and one
    sin per node instead of two of each; |Im k|·τ < 1e-17 is a real mode (no trig). Modes
    that do not pair are kept as they are (Re of their own term)."""
    n = len(k)
    used = [False] * n
    scale = float(np.max(np.abs(crow))) or 1.0
    modes = []
    for j in range(n):
        if used[j]:
            continue
        used[j] = True
        kj, cj = complex(k[j]), crow[j]
        if abs(kj.imag) * tau < REAL_MODE_TOL:
            modes.append((kj.real, 0.0, cj.real.tolist(), cj.imag.tolist()))
            continue
        best, err = None, math.inf
        for i in range(j + 1, n):
            if used[i]:
                continue
            e = abs(complex(k[i]) - kj.conjugate())
            if e < err:
                best, err = i, e
        ok = (best is not None and err <= _C.REL_SLACK * max(1.0, abs(kj))
              and float(np.max(np.abs(crow[best] - cj.conj()))) <= _C.REL_SLACK * scale)
        if ok:
            used[best] = True
            modes.append((kj.real, kj.imag, (2 * cj.real).tolist(), (2 * cj.imag).tolist()))
        else:
            modes.append((kj.real, kj.imag, cj.real.tolist(), cj.imag.tolist()))
    return modes


def block_tables(design, h: float, sampler=None, offset: int = 0, index: int = 0,
                 need_consistent: bool = True) -> BlockTables:
    """Tables of one single-input design at sampling period h (the consistent-scheme part
    only when ``need_consistent``).

    Parameters
    ----------
    design : Design
        The (block's) design.
    h : float
        The sampling period.
    sampler : Sampler, optional
        Its precomputation (built here when None).
    offset : int, optional
        Index of the block's first state in the plant's state.
    index : int, optional
        Index of the block's input.
    need_consistent : bool, optional
        Build the consistent scheme's tables too (False: the explicit scheme's only).
    """
    dil = design.dil
    if not (dil.eigen_ok and dil.real):
        raise DesignError(
            "export: G_d has no real, well-conditioned eigendecomposition; the generated code "
            "evaluates d(-s)x through it (always available under Assumptions 1 and 2)"
        )
    n = design.n
    lam = [float(v) for v in dil.lam]
    H, Hp = dil.H, dil.Hp
    pairs = []  # as Dilation._pairs: w = 1 on, 2 off the diagonal
    for i in range(n):
        for j in range(i, n):
            w = 1.0 if i == j else 2.0
            pairs.append((i, j, w * float(H[i, j]), w * float(Hp[i, j]),
                          float(dil.lam[i] + dil.lam[j])))
    bt = BlockTables(
        n=n, offset=offset, index=index, mu=float(design.mu), rho=float(design.rho), h=float(h),
        tau=n * float(h),
        v_identity=bool(np.array_equal(dil.V, np.eye(n))),
        V=dil.V.tolist(), Vinv=dil.Vinv.tolist(), lam=lam, pairs=pairs, P=dil.P.tolist(),
        alpha=float(dil.alpha), beta=float(dil.beta),
        K=np.asarray(design.K, dtype=float).reshape(-1).tolist(),
        K0=np.asarray(design.K0, dtype=float).reshape(-1).tolist(),
    )
    if not need_consistent:
        return bt
    from ..schemes.sampling import Sampler

    S = sampler if sampler is not None else Sampler(design, h)
    fl = S.flow
    # the same products as Sampler.__init__ builds for consistent_u1
    bt.a = (S.wn @ dil.V).tolist()
    bt.Mc = (dil.Vinv @ fl.left).astype(complex).tolist()
    bt.R = (fl.right @ dil.V).astype(complex).tolist()
    bt.k = [complex(-1j * o) for o in np.asarray(fl.om).tolist()]
    bt.wl = S.wnAhn.tolist()
    bt.taylor_limit = float(fl.taylor_limit) if fl.Atilde_z is not None else 0.0
    if bt.taylor_limit > 0:
        bt.taylor_az = fl.Atilde_z.tolist()
    bt.lam_max = float(np.max(np.abs(dil.lam)))
    bt.cond_coordinates = design.coordinates_condition
    bt.hnorm_range = design.conditioned_hnorm_range()
    bt.log_coef = math.log(abs(design.mu) * design.rho * S.tau)
    bt.rho_mu = fl.rho * fl.mu
    q = _quadrature_tables(S)
    if q is not None:
        tj, Gw, Kl = q
        bt.has_quad = True
        bt.quad_delta = float(S.quad_delta)
        bt.mus_switch = _quad_switch(S)
        bt.mus_switch_single = max(
            bt.mus_switch, math.log(SINGLE_QUAD_DELTA / (abs(design.mu) * design.rho * S.tau)))
        bt.tq = tj.tolist()
        bt.lq = np.log(abs(design.mu) * design.rho * tj).tolist()
        bt.gq = Gw[:, -1].tolist()
        crow = Kl[:, None] * fl.right  # c_k = Σ_l crow_kl y_l
        bt.crow = crow.tolist()
        bt.modes = _real_modes(np.array(bt.k), crow, S.tau)
    return bt


def plant_tables(spec=None, *, design=None, multi_design=None, h=None, scheme="consistent",
                 name="homdisc") -> PlantTables:
    """Tables of the whole plant: from a loaded spec, or from a single-input ``design`` or
    a ``multi_design`` (:class:`~homdisc_cli.synthesis.multi.MultiDesign`) with ``h``.

    Parameters
    ----------
    spec : Spec, optional
        A loaded spec (its design, h and name), or the keywords below.
    design : Design, optional
        A single-input design.
    multi_design : MultiDesign, optional
        A multi-input design.
    h : float, optional
        The sampling period.
    scheme : str, optional
        The exported scheme.
    name : str, optional
        The controller's name (the default prefix).
    """
    need = scheme == "consistent"
    if spec is not None:
        h = float(spec.h)
        name = str(spec.name or name)
        from ..app.design import design_of

        if spec.is_multi:
            multi_design = design_of(spec)
        else:
            design = design_of(spec)
    if h is None:
        raise DesignError("export: the sampling period h is required")
    if multi_design is not None:
        md = multi_design
        if md.transform is not None:
            raise DesignError("export: the plant must be given in block form (no transform)")
        blocks = [
            block_tables(d, h, offset=s.start, index=i, need_consistent=need)
            for i, (d, s) in enumerate(zip(md.designs, md.slices, strict=True))
        ]
        return PlantTables(n=md.n, m=md.m, h=float(h), name=name, blocks=blocks, multi=True,
                           reference=md)
    if design is None:
        raise DesignError("export: give a spec, a design or a multi-input design")
    if design.m != 1:
        raise DesignError("export: a multi-input plant needs the block form (Assumption 2)")
    return PlantTables(n=design.n, m=1, h=float(h), name=name,
                       blocks=[block_tables(design, h, need_consistent=need)], multi=False,
                       reference=design)
