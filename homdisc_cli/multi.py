"""Multi-input plants under Assumption 2 (Corollaries cor:cascade, cor:con_full_MIMO,
cor:con_reduced_MIMO; SPEC §10). Numeric, no I/O.

A plant x' = Ax + Bu with m inputs is in the *block form* of Assumption 2 (eq:AandB_multi)
when, for block sizes n_1 + … + n_m = n, A is block upper triangular with diagonal blocks
A_i (n_i×n_i, nilpotent) and B = blockdiag(B_1, …, B_m) with single-input columns B_i such
that every (A_i, B_i) is controllable. The off-diagonal blocks A_ij (i < j) act only in the
plant: block i is driven by the later blocks, block m is autonomous.

- :func:`check_assumption2` validates the form (each error names the block);
- :func:`design_blocks` designs every block by Theorem thm:hom_control (its own μ_i, ρ_i,
  optional given X_i, Y_i) and returns a :class:`MultiDesign`;
- :func:`make_multi_scheme` builds the sampled-time schemes of the coupled plant. Each
  input u_i uses only x_i and the block's own A_i, B_i, W_{h,i}, Q_{n_i h,i}
  (``consistent``: eq:hom_consist_reduced_MIMO, ``full``: eq:hom_consist_full_MIMO,
  ``explicit``: u_i(x_i) held over the sample, ``semi_implicit``: the per-block HCS
  comparator); ``continuous`` is the sampling-free coupled closed loop (exact by Q_τ for
  every block that is not driven at the moment, an accurate ODE integration otherwise);
- :func:`certify_blocks` certifies every block separately (Corollary cor:con_reduced_MIMO:
  the MIMO scheme is consistent when every block satisfies Theorem thm:consistency and all
  μ_i have the same sign);
- :func:`block_metrics` gives per-block settling times of a simulated trajectory.

Plants in other coordinates (x = T z with z in block form)
-----------------------------------------------------------
:func:`find_block_form` *detects* a block form automatically: for an ordering of the
inputs b_1, …, b_m it builds the flag V_k = span{A^j b_l : l ≤ k, j ≥ 0}; a block form
with this input order exists iff every b_k adds n_k ≥ 1 dimensions and A^{n_k} b_k ∈ V_{k−1}
(the quotient block is then nilpotent). Conversely every block form with this input order has
exactly these V_k as its leading coordinate subspaces, so the test is complete for state
transformations combined with a reordering (and scaling) of the inputs; input *mixing*
(u = M v with M not a scaled permutation) is not searched. The columns of T are the chains
A^{n_k−1} b_k, …, A b_k, b_k, so in z = T⁻¹x every diagonal block is the integrator chain
and B_z = blockdiag(e_{n_k}). All m! input orders are tried (m ≤ 7).

The library uses it with ``design_blocks(A, B, blocks="auto")``: the blocks are designed in
z-coordinates and the schemes, the continuous reference and the simulation act on the
user's x (u = P u_z(T⁻¹x), P the input reordering). The YAML spec / CLI does **not**
transform silently: a spec whose A, B are not in block form is refused, with a message
that says what to provide (A, B in block form and ``blocks``, with x0 in the new
coordinates) and, when :func:`find_block_form` finds one, the block sizes, the input order
and T (see :func:`block_form_hint`).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from .design import Design, design_controller
from .errors import DesignError, HomdiscError, SpecError
from .linalg import controllability_index, is_nilpotent, nilpotency_residual, norm2
from .tables import vec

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

MULTI_SCHEMES = ("explicit", "full", "consistent", "semi_implicit", "continuous")

#: entries of A, B below TOL·max(1, max|A|, max|B|) count as zero in the structure tests
TOL = 1e-12


def block_slices(blocks) -> list[slice]:
    """Slices of the state vector for block sizes ``blocks``."""
    offs = np.cumsum([0, *[int(b) for b in blocks]])
    return [slice(int(a), int(b)) for a, b in zip(offs[:-1], offs[1:], strict=True)]


def _as_AB(A, B):
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise SpecError(f"A: must be a square matrix, got shape {A.shape}")
    n = A.shape[0]
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(n, -1)
    if B.ndim != 2 or B.shape[0] != n:
        raise SpecError(f"B: must have n = {n} rows, got shape {B.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise SpecError("A, B: entries must be finite")
    return A, B


def _rank(M, rtol=1e-9) -> int:
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rtol * max(s[0], 1e-300))) if s[0] > 0 else 0


# ----------------------------------------------------------------------------- structure
def _structure_error(A, B, blocks) -> str | None:
    """The first violation of the block form for ``blocks`` (None if in block form)."""
    scale = TOL * max(1.0, float(np.abs(A).max(initial=0.0)), float(np.abs(B).max(initial=0.0)))
    sl = block_slices(blocks)
    for i, s in enumerate(sl):
        below = A[s.stop :, s]
        if below.size and np.abs(below).max() > scale:
            r, c = np.unravel_index(np.argmax(np.abs(below)), below.shape)
            return (
                f"A: must be block upper triangular for blocks {list(blocks)}: nonzero entries "
                f"below diagonal block {i + 1} (e.g. A[{s.stop + r}][{s.start + c}] = "
                f"{below[r, c]:.6g}, 0-based)"
            )
    for i, s in enumerate(sl):
        col = B[:, i].copy()
        col[s] = 0.0
        if np.abs(col).max(initial=0.0) > scale:
            return (
                f"B: must be block diagonal for blocks {list(blocks)}: column {i + 1} (input of "
                f"block {i + 1}) is nonzero outside rows {s.start + 1}..{s.stop}"
            )
    return None


def check_assumption2(A, B, blocks, nilpotent_tol: float = 1e-6):
    """Validate Assumption 2 (eq:AandB_multi) and return ``[(A_i, B_i)]``.

    Raises :class:`SpecError` for shapes and the block structure (the message says what to
    provide, with a detected block form when one exists) and :class:`DesignError` when a
    diagonal block is not nilpotent or not controllable. Every message names the block.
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
    msg = _structure_error(A, B, blocks)
    if msg is not None:
        raise SpecError(msg + "; " + block_form_hint(A, B, blocks))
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


@dataclass
class BlockForm:
    """x = T z with (A_z, B_z) = (T⁻¹AT, T⁻¹B[:, order]) in the block form of Assumption 2.

    ``order[k]`` is the user's input index (0-based) that drives block k: u[order] = u_z.
    """

    T: np.ndarray
    Tinv: np.ndarray
    order: list[int]
    blocks: list[int]
    Az: np.ndarray
    Bz: np.ndarray
    cond: float

    @property
    def identity(self) -> bool:
        """True when no transformation is needed (T = I, inputs in order)."""
        n = self.T.shape[0]
        return self.order == list(range(len(self.order))) and bool(
            np.allclose(self.T, np.eye(n), atol=1e-12)
        )

    def to_z(self, x):
        return np.asarray(x, dtype=float) @ self.Tinv.T

    def to_x(self, z):
        return np.asarray(z, dtype=float) @ self.T.T

    def u_to_x(self, uz):
        """Inputs of the user's plant from block inputs: u[order[k]] = u_z[k]."""
        uz = np.asarray(uz, dtype=float)
        u = np.empty_like(uz)
        u[..., self.order] = uz
        return u

    def to_dict(self) -> dict:
        return {
            "T": self.T.tolist(),
            "input_order": [k + 1 for k in self.order],
            "blocks": list(self.blocks),
            "cond_T": self.cond,
        }


def _orth_resid(Q, v):
    """v minus its orthogonal projection on the columns of Q (orthonormal), twice."""
    for _ in range(2):
        if Q.shape[1]:
            v = v - Q @ (Q.T @ v)
    return v


def _block_form_for_order(A, B, order, rtol):
    """Chains [A^{n_k−1} b_k, …, b_k] for the input order, or None if no block form."""
    n = A.shape[0]
    Q = np.zeros((n, 0))  # orthonormal basis of V_{k−1}, then of V_{k−1} + chain
    cols, sizes = [], []
    scale = max(1.0, float(np.linalg.norm(A, 2)))
    for k in order:
        b = B[:, k]
        nb = float(np.linalg.norm(b))
        Qprev = Q
        chain, v, j = [], b, 0
        # grow the chain while A^j b adds a direction to V_{k−1} + span(chain)
        while True:
            r = _orth_resid(Q, v)
            if float(np.linalg.norm(r)) <= rtol * scale**j * max(nb, 1e-300) or len(chain) >= n:
                break
            chain.append(v)
            Q = np.column_stack([Q, r / np.linalg.norm(r)])
            v, j = A @ v, j + 1
        nk = len(chain)
        if nk < 1:
            return None
        # nilpotent quotient: A^{n_k} b_k must lie in V_{k−1} itself
        if float(np.linalg.norm(_orth_resid(Qprev, v))) > rtol * scale**nk * max(nb, 1e-300):
            return None
        cols.append(np.column_stack(chain[::-1]))  # [A^{n_k-1} b, ..., A b, b]
        sizes.append(nk)
    T = np.column_stack(cols)
    if T.shape[1] != n:
        return None
    return T, sizes


def find_block_form(A, B, blocks=None, rtol: float = 1e-8, max_inputs: int = 7) -> BlockForm:
    """Detect x = T z and an input order that put (A, B) into the block form of Assumption 2.

    The user's input order is kept when it admits a block form; otherwise the order with the
    best-conditioned T is returned. With ``blocks`` only forms with these block sizes count.
    Raises :class:`SpecError` with the reason when no such form exists.
    """
    A, B = _as_AB(A, B)
    n, m = B.shape
    if m > max_inputs:
        raise SpecError(f"B: block-form detection tries all input orders; m = {m} > {max_inputs}")
    if _rank(B) < m:
        raise SpecError(f"B: rank(B) = {_rank(B)} < m = {m}; Assumption 2 needs independent inputs")
    if not is_nilpotent(A, 1e-8):
        raise SpecError(
            f"A: not nilpotent (residual {nilpotency_residual(A):.3g}), so no block form of "
            "Assumption 2 exists (its diagonal blocks are nilpotent)"
        )
    want = None if blocks is None else [int(b) for b in blocks]
    best = None
    for order in itertools.permutations(range(m)):
        res = _block_form_for_order(A, B, list(order), rtol)
        if res is None or (want is not None and res[1] != want):
            continue
        T, sizes = res
        c = float(np.linalg.cond(T))
        if best is None or c < best[0] * (1 - 1e-9):
            best = (c, T, list(order), sizes)
        if list(order) == list(range(m)):
            break  # the user's own input order works: keep it
    if best is None:
        sizes_txt = "" if want is None else f" with block sizes {want}"
        raise SpecError(
            "A, B: no block form of Assumption 2" + sizes_txt + " under a change of state "
            "coordinates and a reordering of the inputs (for every input order, some b_k adds "
            "no direction or A^{n_k} b_k leaves the span of the earlier blocks; mixing inputs "
            "is not tried)"
        )
    c, T, order, sizes = best
    Tinv = np.linalg.inv(T)
    Az = Tinv @ A @ T
    Bz = Tinv @ B[:, order]
    # clean rounding noise in the structurally zero entries
    tiny = 1e-12 * max(1.0, float(np.abs(Az).max()))
    Az[np.abs(Az) < tiny] = 0.0
    Bz[np.abs(Bz) < 1e-12] = 0.0
    return BlockForm(T=T, Tinv=Tinv, order=order, blocks=sizes, Az=Az, Bz=Bz, cond=c)


def block_form_hint(A, B, blocks=None) -> str:
    """What to provide when (A, B) is not in block form (used in refusal messages)."""
    base = (
        "homdisc needs A, B in the block form of Assumption 2: transform x = T z yourself and "
        "give A := T⁻¹AT, B := T⁻¹B (inputs reordered so that column i drives block i), "
        "`blocks` and x0 := T⁻¹x0"
    )
    try:
        try:
            bf = find_block_form(A, B, blocks)
        except HomdiscError:
            if blocks is None:
                raise
            bf = find_block_form(A, B)
    except HomdiscError as exc:
        return f"{base}; no such T found: {exc}"
    if bf.identity:
        if blocks is not None and list(bf.blocks) == list(blocks):
            return base
        return f"A, B are in the block form of Assumption 2 with blocks {bf.blocks}: give " \
            f"`blocks: {bf.blocks}`"
    order = [k + 1 for k in bf.order]
    tail = f"; one exists: blocks {bf.blocks}, input order {order}"
    if A.shape[0] <= 8:
        tail += f", T = {vec(vec(r) for r in np.atleast_2d(bf.T))}"
    return base + tail + " (homdisc_cli.multi.find_block_form(A, B) computes it)"


# ----------------------------------------------------------------------------- design
@dataclass
class MultiDesign:
    """Per-block designs of Corollary cor:cascade for the coupled plant (A, B).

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
        """A_ij (block row i, block column j; 0-based) of the block form."""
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
) -> MultiDesign:
    """Design every block of an Assumption-2 plant by Theorem thm:hom_control.

    ``blocks``: block sizes, or ``"auto"`` to detect x = T z with :func:`find_block_form`.
    ``mu``, ``rho``: one number for all blocks or one per block. ``overrides`` (alias
    ``XY``): per block ``(X_i, Y_i)``, a dict ``{"X": .., "Y": ..}`` or ``None`` (SDP).
    Errors raised by the single-block design are prefixed with ``block i:``.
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
                                  objective=objective, polish=polish, nilpotent_tol=nilpotent_tol)
        except HomdiscError as exc:
            raise type(exc)(f"block {i + 1}: {exc}") from exc
        designs.append(d)
    return MultiDesign(A=A, B=B, Az=Az, Bz=Bz, blocks=[int(b) for b in blocks], designs=designs,
                       transform=transform)


# ----------------------------------------------------------------------------- schemes
class MultiScheme:
    """u = (u_1(x_1), …, u_m(x_m)) with one single-input scheme per block (SPEC §10).

    Same interface as :class:`homdisc_cli.sampling.Scheme`: ``name``, ``reset()``,
    ``control(x)`` (one state (n,) -> (m,), in the user's coordinates and input order),
    ``batch(X)`` for stateless schemes, ``exact_flow`` (False), and ``subschemes``.
    """

    exact_flow = False

    def __init__(self, name: str, md: MultiDesign, h: float, samplers=None):
        from .sampling import Sampler, make_scheme

        if name not in MULTI_SCHEMES or name == "continuous":
            raise DesignError(f"unknown multi-input scheme {name!r}; use one of {MULTI_SCHEMES}")
        if not h > 0:
            raise DesignError(f"h: sampling period must be > 0 (got {h})")
        self.name, self.md, self.h = name, md, float(h)
        self.stateful = name == "full"
        if samplers is None and name in ("full", "consistent"):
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
        z = self._z(np.asarray(x, dtype=float))
        uz = np.concatenate(
            [np.atleast_1d(sc.control(z[s])) for sc, s in zip(self.subschemes, self.md.slices,
                                                                strict=True)]
        )
        return self._u(uz)

    def batch(self, X):
        if self.stateful:
            raise DesignError("the full scheme is stateful; call control() sample by sample")
        Z = self._z(np.atleast_2d(np.asarray(X, dtype=float)))
        uz = np.column_stack(
            [sc.batch(Z[:, s]) for sc, s in zip(self.subschemes, self.md.slices, strict=True)]
        )
        return self._u(uz)


class MultiContinuous:
    """Sampling-free closed loop of the coupled plant, u = (u_1(x_1), …, u_m(x_m)).

    ``advance(tau, x)`` propagates it: a block whose drivers are identically zero (all later
    blocks it is coupled to are at 0 and undriven themselves) follows its exact flow Q_τ
    (cor:hom_solution), so it reaches 0 exactly in finite time; the others are integrated
    together with scipy's DOP853 (rtol ``rtol``), the undriven blocks entering as exact flows.
    ``continuous(x)`` = ``control(x)`` = the continuous control u(x).
    """

    name = "continuous"
    exact_flow = True
    stateful = False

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
        x = np.asarray(x, dtype=float)
        tf = self.md.transform
        z = x if tf is None else tf.to_z(x)
        uz = self._uz(z)
        return uz if tf is None else tf.u_to_x(uz)

    control = continuous

    def batch(self, X):
        return np.array([self.continuous(x) for x in np.atleast_2d(X)])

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
        """State of the continuous coupled closed loop τ after x (x of shape (n,))."""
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
        if not sol.success:  # pragma: no cover - solver failure
            raise DesignError(f"continuous reference: ODE solver failed ({sol.message})")
        out[idx] = sol.y[:, -1]
        return out


def make_multi_scheme(name: str, md: MultiDesign, h: float, samplers=None):
    """Build multi-input scheme ``name`` (one of :data:`MULTI_SCHEMES`) for (md, h)."""
    if name == "continuous":
        return MultiContinuous(md, h)
    return MultiScheme(name, md, h, samplers)


# ----------------------------------------------------------------------------- certify
def certify_blocks(md: MultiDesign, h: float | None = None, **kwargs) -> list:
    """Certificate of every block (Corollary cor:con_reduced_MIMO): a list of the certify
    engine's ``certify_design(design_i, h=h, **kwargs)`` results, one per block.

    The MIMO consistent scheme is a consistent discretization when every block's certificate
    holds and all μ_i have the same sign (:func:`mimo_certificate`).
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
    """JSON-ready MIMO certificate: per-block certificates (``blocks``, each the block's
    ``Certificate.to_dict()`` + ``index``, ``size``, ``mu``, ``rho``) and the verdict of
    Corollary cor:con_reduced_MIMO (``holds`` = every block holds and the μ_i share a sign).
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
            f"Corollary cor:con_reduced_MIMO: the consistency condition holds on the grid for "
            f"every block ({md.m} blocks, all mu_i {'< 0' if md.mus[0] < 0 else '> 0'}), so the "
            "per-block consistent scheme is a consistent discretization of the cascade control "
            "on this grid; numerical evidence, not a proof."
        )
    elif not sign:
        verdict = (
            "Corollary cor:con_reduced_MIMO does not apply: the mu_i do not all have the same "
            f"sign ({md.mus}); per-block results are reported"
            + (f", and the condition fails for block(s) {failing}." if failing else ".")
        )
    else:
        verdict = (
            f"The consistency condition fails on the grid for block(s) {failing}; Corollary "
            "cor:con_reduced_MIMO gives no consistency for the cascade."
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
    """Corollary cor:con_reduced_MIMO asks μ_i < 0 for all i or μ_i > 0 for all i."""
    mus = list(mus)
    return all(v < 0 for v in mus) or all(v > 0 for v in mus)


# ----------------------------------------------------------------------------- metrics
def block_metrics(t, X, blocks, tol: float = 1e-9) -> list[dict]:
    """Per-block settling time (SPEC §11 on ‖x_i‖₂), final and max norm of a trajectory.

    ``t`` (N,), ``X`` (N, n) sampled states (in the block coordinates). ``settling_time`` is
    the first sample time after which ‖x_{i,k}‖₂ ≤ tol for every later sample, else None.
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
