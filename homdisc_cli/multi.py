"""Multi-input plants under Assumption 2 (Corollaries 2, 3, 4; docs/theory.md, section
12). Numeric, no I/O.

A plant x' = Ax + Bu with m inputs is in the *block form* of Assumption 2 (equation (4))
when, for block sizes n_1 + … + n_m = n, A is block upper triangular with diagonal blocks
A_i (n_i×n_i, nilpotent) and B = blockdiag(B_1, …, B_m) with single-input columns B_i such
that every (A_i, B_i) is controllable. The off-diagonal blocks A_ij (i < j) act only in the
plant: block i is driven by the later blocks, block m is autonomous.

- :func:`check_assumption2` validates the form (each error names the block);
- :func:`design_blocks` designs every block by Theorem 3 (its own μ_i, ρ_i,
  optional given X_i, Y_i) and returns a :class:`MultiDesign`;
- :func:`make_multi_scheme` builds the sampled-time schemes of the coupled plant. Each
  input u_i uses only x_i and the block's own A_i, B_i, W_{h,i}, Q_{n_i h,i}
  (``consistent``: equation (40), ``full``: equation (39),
  ``explicit``: u_i(x_i) held over the sample, ``semi_implicit``: the per-block HCS
  comparator); ``continuous`` is the sampling-free coupled closed loop (exact by Q_τ for
  every block that is not driven at the moment, an accurate ODE integration otherwise);
- :func:`certify_blocks` certifies every block separately (Corollary 4:
  the MIMO scheme is consistent when every block satisfies Theorem 5 and all
  μ_i have the same sign);
- :func:`block_metrics` gives per-block settling times of a simulated trajectory.

Plants in other coordinates (x = T z with z in block form)
-----------------------------------------------------------
:func:`find_block_form` (in :mod:`homdisc_cli.blockform`, re-exported here) detects a
block form. The library uses it with ``design_blocks(A, B, blocks="auto")``: the blocks are
designed in z-coordinates and the schemes, the continuous reference and the simulation act
on the user's x (u = P u_z(T⁻¹x), P the input reordering). The YAML spec does the same
with ``blocks: auto`` only: without it a spec whose A, B are not in block form is refused,
with a message that says what to provide (A, B in block form and ``blocks``, with x0 in the
new coordinates, or ``blocks: auto``) and, when :func:`find_block_form` finds one, the
block sizes, the input order and T (see :func:`block_form_hint`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .blockform import (  # BlockForm, find_block_form, ... are re-exported from here
    BlockForm,
    _as_AB,
    block_form_hint,
    block_form_violation,
    block_slices,
    find_block_form,
)
from .design import Design, design_controller
from .errors import DesignError, HomdiscError, SpecError
from .linalg import controllability_index, is_nilpotent, nilpotency_residual, norm2
from .registry import MULTI_SCHEMES, SAMPLER_SCHEMES, check_name
from .scheme import ExactFlowScheme, Scheme

__all__ = [
    "MULTI_SCHEMES",
    "BlockForm",
    "MultiDesign",
    "MultiScheme",
    "MultiContinuous",
    "check_assumption2",
    "find_block_form",
    "block_form_hint",
    "design_blocks",
    "make_multi_scheme",
    "certify_blocks",
    "mimo_certificate",
    "same_sign",
    "block_metrics",
    "block_slices",
]



def check_assumption2(A, B, blocks, nilpotent_tol: float = 1e-6):
    """Validate Assumption 2 (the block form, equation (4)) and return ``[(A_i, B_i)]``.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    blocks : sequence of int
        Block sizes n_1, …, n_m (sum n, one per column of B).
    nilpotent_tol : float, optional
        Tolerance of the nilpotency test of the diagonal blocks.

    Returns
    -------
    list of (ndarray, ndarray)
        The diagonal blocks (A_i, B_i).

    Raises
    ------
    SpecError
        For shapes and the block structure (the message says what to provide, with a
        detected block form when one exists).
    DesignError
        When a diagonal block is not nilpotent or not controllable. Every message names
        the block.
    """
    A, B = _as_AB(A, B)
    n, m = B.shape
    try:
        blocks = [int(b) for b in blocks]
    except (TypeError, ValueError):
        raise SpecError(f"blocks: must be a list of block sizes, got {blocks!r}") from None
    if not blocks or any(b < 1 for b in blocks):
        raise SpecError(f"blocks: sizes must be >= 1, got {blocks}")
    if sum(blocks) != n:
        raise SpecError(f"blocks: sizes {blocks} sum to {sum(blocks)}, expected n = {n}")
    if len(blocks) != m:
        raise SpecError(
            f"blocks: {len(blocks)} blocks but B has m = {m} columns (one input per block)"
        )
    bad = block_form_violation(A, B, blocks)
    if bad is not None:
        raise SpecError(f"{bad[0]}: {bad[1]}; " + block_form_hint(A, B, blocks))
    out = []
    for i, s in enumerate(block_slices(blocks)):
        Ai, Bi = A[s, s].copy(), B[s, i : i + 1].copy()
        ni = Ai.shape[0]
        if not is_nilpotent(Ai, nilpotent_tol):
            raise DesignError(
                f"block {i + 1}: A_{i + 1} (rows/cols {s.start + 1}..{s.stop}) is not nilpotent "
                f"(residual ‖A_i^n_i‖ = {nilpotency_residual(Ai):.3g}); Assumption 2 needs "
                "nilpotent diagonal blocks"
            )
        k_i, r = controllability_index(Ai, Bi)
        if k_i is None:
            raise DesignError(
                f"block {i + 1}: the pair (A_{i + 1}, B_{i + 1}) is not controllable "
                f"(rank of [B_i, A_i B_i, ...] is {r} < n_{i + 1} = {ni})"
            )
        out.append((Ai, Bi))
    return out


# ----------------------------------------------------------------------------- design
@dataclass
class MultiDesign:
    """Per-block designs of Corollary 2 for the coupled plant (A, B).

    ``A``, ``B`` are the user's matrices; when ``transform`` is set the blocks live in
    z = T⁻¹x and ``Az``, ``Bz`` are the block form, else ``Az``, ``Bz`` are ``A``, ``B``.
    """

    A: np.ndarray
    B: np.ndarray
    Az: np.ndarray
    Bz: np.ndarray
    blocks: list[int]
    designs: list[Design]
    transform: BlockForm | None = None
    slices: list[slice] = field(default_factory=list)

    def __post_init__(self):
        if not self.slices:
            self.slices = block_slices(self.blocks)

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def m(self) -> int:
        return len(self.blocks)

    @property
    def mus(self) -> list[float]:
        return [d.mu for d in self.designs]

    @property
    def rhos(self) -> list[float]:
        return [d.rho for d in self.designs]

    def coupling(self, i: int, j: int) -> np.ndarray:
        """A_ij (block row i, block column j; 0-based) of the block form.

        Parameters
        ----------
        i, j : int
            Block row and column (0-based).

        Returns
        -------
        ndarray, shape (n_i, n_j)
        """
        return self.Az[self.slices[i], self.slices[j]]

    def to_dict(self) -> dict:
        """JSON-ready: ``blocks`` = per-block design dicts (+ ``index`` (1-based), ``size``,
        ``offset`` (0-based first state)), and the coupled-plant data."""
        blocks = []
        for i, (d, s) in enumerate(zip(self.designs, self.slices, strict=True)):
            blocks.append({"index": i + 1, "size": self.blocks[i], "offset": s.start,
                           **d.to_dict()})
        out = {
            "multi_input": True,
            "n": self.n,
            "m": self.m,
            "block_sizes": list(self.blocks),
            "mu": self.mus,
            "rho": self.rhos,
            "coupling_norm": float(np.linalg.norm(np.triu(self.Az, 0) - _blockdiag_of(self))),
            "blocks": blocks,
        }
        if self.transform is not None:
            out["transform"] = self.transform.to_dict()
        return out


def _blockdiag_of(md: MultiDesign) -> np.ndarray:
    D = np.zeros_like(md.Az)
    for s in md.slices:
        D[s, s] = md.Az[s, s]
    return D


def _per_block(name, v, m):
    if v is None:
        raise DesignError(f"{name}: required (one value per block)")
    if np.ndim(v) == 0:
        return [float(v)] * m
    v = [float(e) for e in v]
    if len(v) != m:
        raise DesignError(f"{name}: expected {m} values (one per block), got {len(v)}")
    return v


def design_blocks(
    A,
    B,
    blocks,
    mu,
    rho,
    overrides=None,
    XY=None,
    normalization: str = "x11",
    objective: str | None = None,
    polish: bool = True,
    nilpotent_tol: float = 1e-6,
    method: str = "sdp",
) -> MultiDesign:
    """Design every block of an Assumption-2 plant by the design theorem (Theorem 3).

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    blocks : sequence of int or "auto"
        Block sizes, or ``"auto"`` to detect x = T z with :func:`find_block_form`.
    mu, rho : float or sequence of float
        One number for all blocks or one per block.
    overrides : sequence, optional
        Per block ``(X_i, Y_i)``, a dict ``{"X": .., "Y": ..}`` or ``None`` (solve the SDP).
    XY : sequence, optional
        Alias of ``overrides``.
    normalization : str, optional
        One of ``registry.NORMALIZATIONS``.
    objective : str, optional
        One of ``registry.OBJECTIVES`` (default: the design's default).
    polish : bool, optional
        Polish given X, Y onto the LMI equality.
    nilpotent_tol : float, optional
        Tolerance of the nilpotency test.
    method : str, optional
        ``sdp`` (default) or ``block``: how X, Y of a block without given values are found.

    Returns
    -------
    MultiDesign

    Raises
    ------
    SpecError, DesignError
        Errors of the single-block design are prefixed with ``block i:``.
    """
    A, B = _as_AB(A, B)
    transform = None
    if isinstance(blocks, str):
        if blocks != "auto":
            raise SpecError(f"blocks: a list of sizes or 'auto', got {blocks!r}")
        transform = find_block_form(A, B)
        Az, Bz, blocks = transform.Az, transform.Bz, transform.blocks
    else:
        Az, Bz = A, B
    pairs = check_assumption2(Az, Bz, blocks, nilpotent_tol)
    m = len(pairs)
    mus, rhos = _per_block("mu", mu, m), _per_block("rho", rho, m)
    if overrides is None:
        overrides = XY
    if overrides is None:
        overrides = [None] * m
    if len(overrides) != m:
        raise DesignError(f"design: {len(overrides)} per-block X/Y overrides for {m} blocks")
    designs = []
    for i, ((Ai, Bi), mu_i, rho_i, ov) in enumerate(
        zip(pairs, mus, rhos, overrides, strict=True)
    ):
        if isinstance(ov, dict):
            ov = None if ov.get("X") is None else (ov["X"], ov["Y"])
        X, Y = (None, None) if ov is None else ov
        try:
            d = design_controller(Ai, Bi, mu_i, rho_i, X=X, Y=Y, normalization=normalization,
                                  objective=objective, polish=polish, nilpotent_tol=nilpotent_tol,
                                  method=method)
        except HomdiscError as exc:
            raise type(exc)(f"block {i + 1}: {exc}") from exc
        designs.append(d)
    return MultiDesign(A=A, B=B, Az=Az, Bz=Bz, blocks=[int(b) for b in blocks], designs=designs,
                       transform=transform)


# ----------------------------------------------------------------------------- schemes
class MultiScheme(Scheme):
    """u = (u_1(x_1), …, u_m(x_m)) with one single-input scheme per block (docs/theory.md,
    section 12).

    Implements :class:`homdisc_cli.scheme.Scheme`: ``name``, ``h``, ``stateful``, ``reset()``,
    ``control(x)`` (one state (n,) -> (m,), in the user's coordinates and input order),
    ``batch(X)`` for stateless schemes, ``exact_flow`` (False), and ``subschemes``.
    """

    exact_flow = False

    def __init__(self, name: str, md: MultiDesign, h: float, samplers=None):
        from .sampling import Sampler, make_scheme

        check_name(name, [s for s in MULTI_SCHEMES if s != "continuous"],
                   "multi-input scheme", error=DesignError)
        if not h > 0:
            raise DesignError(f"h: sampling period must be > 0 (got {h})")
        self.name, self.md, self.h = name, md, float(h)
        self.stateful = name == "full"
        if samplers is None and name in SAMPLER_SCHEMES:
            samplers = []
            for i, d in enumerate(md.designs):
                try:
                    samplers.append(Sampler(d, h))
                except HomdiscError as exc:
                    raise type(exc)(f"block {i + 1}: {exc}") from exc
        self.samplers = samplers
        self.subschemes = [
            make_scheme(name, d, h, None if samplers is None else samplers[i])
            for i, d in enumerate(md.designs)
        ]

    def reset(self):
        for s in self.subschemes:
            s.reset()

    def _z(self, x):
        tf = self.md.transform
        return x if tf is None else tf.to_z(x)

    def _u(self, uz):
        tf = self.md.transform
        return uz if tf is None else tf.u_to_x(uz)

    def control(self, x):
        """The inputs u_k for one measured state.

        Parameters
        ----------
        x : ndarray, shape (n,)
            The state in the user's coordinates.

        Returns
        -------
        ndarray, shape (m,)
            The inputs in the user's input order.
        """
        z = self._z(np.asarray(x, dtype=float))
        uz = np.concatenate(
            [np.atleast_1d(sc.control(z[s])) for sc, s in zip(self.subschemes, self.md.slices,
                                                                strict=True)]
        )
        return self._u(uz)

    def batch(self, X):
        """The inputs for many states (stateless schemes only).

        Parameters
        ----------
        X : ndarray, shape (N, n)

        Returns
        -------
        ndarray, shape (N, m)

        Raises
        ------
        DesignError
            For the stateful ``full`` scheme.
        """
        if self.stateful:
            raise DesignError("the full scheme is stateful; call control() sample by sample")
        Z = self._z(np.atleast_2d(np.asarray(X, dtype=float)))
        uz = np.column_stack(
            [sc.batch(Z[:, s]) for sc, s in zip(self.subschemes, self.md.slices, strict=True)]
        )
        return self._u(uz)

    def batch_stepper(self):
        """A fresh per-sample input function for N trajectories advanced together (one
        stepper per block; the ``full`` scheme keeps each block's n_i-input window).

        Returns
        -------
        callable
            ``step(X)``: (N, n) measured states (user's coordinates) -> (N, m) inputs.
        """
        steps = [sc.batch_stepper() for sc in self.subschemes]
        slices = self.md.slices

        def step(X):
            Z = self._z(np.atleast_2d(np.asarray(X, dtype=float)))
            return self._u(np.column_stack([f(Z[:, s]) for f, s in zip(steps, slices,
                                                                        strict=True)]))

        return step


class MultiContinuous(ExactFlowScheme):
    """Sampling-free closed loop of the coupled plant, u = (u_1(x_1), …, u_m(x_m)).
    Implements :class:`homdisc_cli.scheme.ExactFlowScheme`.

    ``advance(tau, x)`` propagates it: a block whose drivers are identically zero (all later
    blocks it is coupled to are at 0 and undriven themselves) follows its exact flow Q_τ
    (Corollary 1), so it reaches 0 exactly in finite time; the others are integrated
    together with scipy's DOP853 (rtol ``rtol``), the undriven blocks entering as exact flows.
    ``continuous(x)`` = ``control(x)`` = the continuous control u(x).
    """

    name = "continuous"
    exact_flow = True
    stateful = False
    vector_advance = False

    def __init__(self, md: MultiDesign, h: float | None = None, rtol: float = 1e-10,
                 atol: float = 1e-14):
        from .flow import Flow

        if any(d.mu == 0 for d in md.designs):
            raise DesignError("the continuous reference needs mu_i != 0 in every block")
        self.md, self.h = md, h
        self.flows = [Flow(d) for d in md.designs]
        self.rtol, self.atol = rtol, atol
        self.ode_steps = 0  # number of advance() calls that needed the ODE solver

    def reset(self):
        pass

    def _uz(self, z):
        from .control import continuous_control1

        return np.concatenate(
            [np.atleast_1d(continuous_control1(d, z[s])) for d, s in zip(self.md.designs,
                                                                         self.md.slices,
                                                                         strict=True)]
        )

    def continuous(self, x):
        """The continuous control u(x) = (u_1(x_1), …, u_m(x_m)).

        Parameters
        ----------
        x : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (m,)
        """
        x = np.asarray(x, dtype=float)
        tf = self.md.transform
        z = x if tf is None else tf.to_z(x)
        uz = self._uz(z)
        return uz if tf is None else tf.u_to_x(uz)

    control = continuous

    def batch(self, X):
        """u(x) for many states.

        Parameters
        ----------
        X : ndarray, shape (N, n)

        Returns
        -------
        ndarray, shape (N, m)
        """
        return np.array([self.continuous(x) for x in np.atleast_2d(X)])

    def batch_stepper(self):
        """The per-sample input function u(x) for N trajectories (stateless).

        Returns
        -------
        callable
            ``step(X)``: (N, n) -> (N, m).
        """
        return self.batch

    def _free(self, z):
        """free[i]: block i is undriven on the whole step (see class docstring)."""
        md = self.md
        m = md.m
        free = [False] * m
        for i in range(m - 1, -1, -1):
            ok = True
            for j in range(i + 1, m):
                if np.any(md.coupling(i, j) != 0) and not (
                    free[j] and not np.any(z[md.slices[j]])
                ):
                    ok = False
                    break
            free[i] = ok
        return free

    def advance(self, tau, x):
        """State of the continuous coupled closed loop τ after x.

        Parameters
        ----------
        tau : float
            Time step (≥ 0).
        x : ndarray, shape (n,)
            The state, in the user's coordinates.

        Returns
        -------
        ndarray, shape (n,)

        Raises
        ------
        DesignError
            When the ODE solver fails on a driven block.
        """
        x = np.asarray(x, dtype=float)
        tf = self.md.transform
        z = x if tf is None else tf.to_z(x)
        z1 = self._advance_z(float(tau), z)
        return z1 if tf is None else tf.to_x(z1)

    def _advance_z(self, tau, z):
        md = self.md
        if tau <= 0:
            return z.copy()
        free = self._free(z)
        out = np.empty_like(z)
        for i, s in enumerate(md.slices):
            if free[i]:
                out[s] = self.flows[i].advance1(tau, z[s])
        driven = [i for i in range(md.m) if not free[i]]
        if not driven:
            return out
        from scipy.integrate import solve_ivp

        from .control import continuous_control1

        self.ode_steps += 1
        idx = np.concatenate([np.arange(md.slices[i].start, md.slices[i].stop) for i in driven])
        free_idx = [i for i in range(md.m) if free[i]]
        z0 = z.copy()

        def full_state(t, y):
            zz = np.empty_like(z0)
            zz[idx] = y
            for i in free_idx:
                s = md.slices[i]
                zz[s] = self.flows[i].advance1(t, z0[s]) if t > 0 else z0[s]
            return zz

        def rhs(t, y):
            zz = full_state(t, y)
            dz = md.Az @ zz
            for i in driven:
                s = md.slices[i]
                dz[s] += md.Bz[s, i] * continuous_control1(md.designs[i], zz[s])[0]
            return dz[idx]

        scale = max(1.0, float(np.abs(z0).max()))
        sol = solve_ivp(rhs, (0.0, tau), z0[idx], method="DOP853", rtol=self.rtol,
                        atol=self.atol * scale)
        if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
            # the ODE solver gave up (the state left the float range): a divergence of this
            # run, reported by the simulator like the other schemes', not bad input
            out[:] = np.nan
            return out
        out[idx] = sol.y[:, -1]
        return out


def make_multi_scheme(name: str, md: MultiDesign, h: float, samplers=None):
    """Build multi-input scheme ``name`` (one of :data:`MULTI_SCHEMES`) for (md, h).

    Parameters
    ----------
    name : str
        The scheme name.
    md : MultiDesign
        The per-block designs.
    h : float
        Sampling period.
    samplers : list of sampling.Sampler, optional
        Per-block samplers to reuse (built when needed and not given).

    Returns
    -------
    MultiScheme or MultiContinuous
        An implementation of :class:`homdisc_cli.scheme.Scheme`.

    Raises
    ------
    DesignError
        Unknown name, or a block whose scheme cannot be built.
    """
    check_name(name, MULTI_SCHEMES, "multi-input scheme", error=DesignError)
    if name == "continuous":
        return MultiContinuous(md, h)
    return MultiScheme(name, md, h, samplers)


# ----------------------------------------------------------------------------- certify
def certify_blocks(md: MultiDesign, h: float | None = None, **kwargs) -> list:
    """Certificate of every block (Corollary 4, the reduced multi-input scheme).

    The MIMO consistent scheme is a consistent discretization when every block's
    certificate holds and all μ_i have the same sign (:func:`mimo_certificate`).

    Parameters
    ----------
    md : MultiDesign
    h : float, optional
        Sampling period (for ``radius_at_h``).
    **kwargs
        Passed to ``certify.certify_design`` for every block.

    Returns
    -------
    list of certify.Certificate
        One per block.

    Raises
    ------
    HomdiscError
        Prefixed with ``block i:``.
    """
    from .certify import certify_design

    out = []
    for i, d in enumerate(md.designs):
        try:
            out.append(certify_design(d, h=h, **kwargs))
        except HomdiscError as exc:
            raise type(exc)(f"block {i + 1}: {exc}") from exc
    return out


def mimo_certificate(md: MultiDesign, certs) -> dict:
    """JSON-ready MIMO certificate.

    Parameters
    ----------
    md : MultiDesign
    certs : list of certify.Certificate
        One per block.

    Returns
    -------
    dict
        Per-block certificates (``blocks``, each the block's ``Certificate.to_dict()`` +
        ``index``, ``size``, ``mu``, ``rho``) and the verdict of the multi-input corollary
        (``holds`` = every block holds and the μ_i share a sign).
    """
    blocks = []
    for i, (d, c) in enumerate(zip(md.designs, certs, strict=True)):
        cd = c.to_dict() if hasattr(c, "to_dict") else dict(c)
        blocks.append({"index": i + 1, "size": md.blocks[i], "mu": d.mu, "rho": d.rho, **cd})
    each = [bool(getattr(c, "holds", False)) for c in certs]
    sign = same_sign(md.mus)
    holds = all(each) and sign
    failing = [i + 1 for i, ok in enumerate(each) if not ok]
    if holds:
        verdict = (
            f"Corollary 4: the consistency condition holds on the grid for "
            f"every block ({md.m} blocks, all mu_i {'< 0' if md.mus[0] < 0 else '> 0'}), so the "
            "per-block consistent scheme is a consistent discretization of the cascade control "
            "on this grid; numerical evidence, not a proof."
        )
    elif not sign:
        verdict = (
            "Corollary 4 does not apply: the mu_i do not all have the same "
            f"sign ({md.mus}); per-block results are reported"
            + (f", and the condition fails for block(s) {failing}." if failing else ".")
        )
    else:
        verdict = (
            f"The consistency condition fails on the grid for block(s) {failing}; Corollary "
            "Corollary 4 gives no consistency for the cascade."
        )
    return {
        "multi_input": True,
        "holds": holds,
        "same_sign": sign,
        "blocks_holding": each,
        "verdict": verdict,
        "blocks": blocks,
    }


def same_sign(mus) -> bool:
    """Whether all μ_i < 0 or all μ_i > 0 (the multi-input corollary asks for it).

    Parameters
    ----------
    mus : sequence of float

    Returns
    -------
    bool
    """
    mus = list(mus)
    return all(v < 0 for v in mus) or all(v > 0 for v in mus)


# ----------------------------------------------------------------------------- metrics
def block_metrics(t, X, blocks, tol: float = 1e-9) -> list[dict]:
    """Per-block settling time (on ‖x_i‖₂), final and max norm of a trajectory.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times.
    X : ndarray, shape (N, n)
        Sampled states, in the block coordinates.
    blocks : sequence of int
        Block sizes.
    tol : float, optional
        Settling threshold: ``settling_time`` is the first sample time after which
        ‖x_{i,k}‖₂ ≤ tol for every later sample, else None.

    Returns
    -------
    list of dict
        One per block.
    """
    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    out = []
    for i, s in enumerate(block_slices(blocks)):
        with np.errstate(over="ignore", invalid="ignore"):
            r = norm2(X[:, s], axis=1)
        bad = ~(r <= tol)  # NaN counts as not settled
        if not np.any(bad):
            ts = float(t[0])
        else:
            last = int(np.flatnonzero(bad)[-1])
            ts = float(t[last + 1]) if last + 1 < len(t) else None
        fin = np.isfinite(r)
        out.append({
            "index": i + 1,
            "size": s.stop - s.start,
            "settling_time": ts,
            "final_norm": float(r[-1]) if np.isfinite(r[-1]) else None,
            "max_norm": float(r[fin].max()) if np.any(fin) else None,
        })
    return out
