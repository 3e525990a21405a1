"""The block form of Assumption 2 (equation (4) of the paper): its slices, the one
structure check, and the detection of a block form in other coordinates. Numeric
(numpy only, cheap to import: the spec loader uses it), no I/O.

A plant x' = Ax + Bu with m inputs is in *block form* for block sizes n_1 + … + n_m = n
when A is block upper triangular and B = blockdiag(B_1, …, B_m) with single-input
columns. :func:`block_form_violation` is the one test of that structure, used by the spec
loader (``config``) and by ``multi.check_assumption2`` alike: an entry counts as zero when
``|a| ≤ TOL · max(1, max|A|, max|B|)`` (so rounding noise such as 1e-17 in a cascade is
accepted by both, and a real coupling is refused by both with the same message).

:func:`find_block_form` *detects* a block form automatically: for an ordering of the
inputs b_1, …, b_m it builds the flag V_k = span{A^j b_l : l ≤ k, j ≥ 0}; a block form
with this input order exists iff every b_k adds n_k ≥ 1 dimensions and A^{n_k} b_k ∈ V_{k−1}
(the quotient block is then nilpotent). Conversely every block form with this input order has
exactly these V_k as its leading coordinate subspaces, so the test is complete for state
transformations combined with a reordering (and scaling) of the inputs; input *mixing*
(u = M v with M not a scaled permutation) is not searched. The columns of T are the chains
A^{n_k−1} b_k, …, A b_k, b_k, so in z = T⁻¹x every diagonal block is the integrator chain
and B_z = blockdiag(e_{n_k}). All m! input orders are tried (m ≤ 7).
:func:`block_form_hint` turns that into what a refusal message tells the user to provide.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..errors import HomdiscError, SpecError
from . import constants as _C
from .linalg import controllability_index, is_nilpotent, nilpotency_residual, numerical_rank
from .text import num, vec

__all__ = [
    "block_controllability_violation",
    "TOL",
    "BlockForm",
    "block_slices",
    "block_form_violation",
    "find_block_form",
    "block_form_hint",
]

#: entries of A, B below TOL·max(1, max|A|, max|B|) count as zero in the structure tests
TOL = 1e-12
#: the block-form detection needs A nilpotent to this relative tolerance (its chains are
#: built from exact powers of A); also its rank tolerance
NILPOTENT_RTOL = 1e-8


def block_slices(blocks) -> list[slice]:
    """Slices of the state vector for block sizes ``blocks``.

    Parameters
    ----------
    blocks : sequence of int

    Returns
    -------
    list of slice
    """
    offs = np.cumsum([0, *[int(b) for b in blocks]])
    return [slice(int(a), int(b)) for a, b in zip(offs[:-1], offs[1:], strict=True)]


def _as_AB(A, B):
    if B is None and hasattr(A, "A") and hasattr(A, "B"):  # a state-space object
        A, B = A.A, A.B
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





def block_controllability_violation(A, B, blocks) -> str | None:
    """Why a diagonal block pair (A_i, B_i) of the block form is not controllable, or None:
    the one per-block controllability check (the spec and ``check_assumption2``).

    Parameters
    ----------
    A : ndarray
        (n, n) plant matrix in block form.
    B : ndarray
        (n, m) input matrix in block form.
    blocks : sequence of int
        Block sizes.

    Returns
    -------
    str or None
        ``block i pair is not controllable (rank ... is r < n_i)``.
    """
    for i, s in enumerate(block_slices(blocks)):
        k_i, r_i = controllability_index(A[s, s], B[s, i : i + 1])
        if k_i is None:
            return (f"block {i + 1} pair is not controllable (rank of [B_i, A_i B_i, ...] is "
                    f"{r_i} < {s.stop - s.start})")
    return None


def block_form_violation(A, B, blocks) -> tuple[str, str] | None:
    """The first violation of the block form for ``blocks``, or None when in block form.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    blocks : sequence of int
        Block sizes (sum n, one per column of B).

    Returns
    -------
    tuple of (str, str) or None
        ``(field, reason)``: ``field`` is ``"A"`` or ``"B"``; entries at most
        ``TOL · max(1, max|A|, max|B|)`` in absolute value count as zero.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    scale = TOL * max(1.0, float(np.abs(A).max(initial=0.0)), float(np.abs(B).max(initial=0.0)))
    sl = block_slices(blocks)
    for i, s in enumerate(sl):
        below = A[s.stop :, s]
        if below.size and np.abs(below).max() > scale:
            r, c = np.unravel_index(np.argmax(np.abs(below)), below.shape)
            return "A", (
                f"must be block upper triangular for blocks {list(blocks)}: nonzero entries "
                f"below diagonal block {i + 1} (e.g. A[{s.stop + r}][{s.start + c}] = "
                f"{num(float(below[r, c]))}, 0-based)"
            )
    for i, s in enumerate(sl):
        col = B[:, i].copy()
        col[s] = 0.0
        if np.abs(col).max(initial=0.0) > scale:
            return "B", (
                f"must be block diagonal for blocks {list(blocks)}: column {i + 1} (input of "
                f"block {i + 1}) is nonzero outside rows {s.start + 1}..{s.stop}"
            )
    return None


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
            np.allclose(self.T, np.eye(n), atol=_C.ROUNDOFF_RTOL)
        )

    def to_z(self, x):
        """z = T⁻¹x.

        Parameters
        ----------
        x : array_like, shape (..., n)

        Returns
        -------
        ndarray, shape (..., n)
        """
        return np.asarray(x, dtype=float) @ self.Tinv.T

    def to_x(self, z):
        """x = T z.

        Parameters
        ----------
        z : array_like, shape (..., n)

        Returns
        -------
        ndarray, shape (..., n)
        """
        return np.asarray(z, dtype=float) @ self.T.T

    def u_to_x(self, uz):
        """Inputs of the user's plant from block inputs: u[order[k]] = u_z[k].

        Parameters
        ----------
        uz : array_like, shape (..., m)

        Returns
        -------
        ndarray, shape (..., m)
        """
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
            small = float(np.linalg.norm(r)) <= rtol * scale**j * max(nb, _C.SCALE_FLOOR)
            if small or len(chain) >= n:
                break
            chain.append(v)
            Q = np.column_stack([Q, r / np.linalg.norm(r)])
            v, j = A @ v, j + 1
        nk = len(chain)
        if nk < 1:
            return None
        # nilpotent quotient: A^{n_k} b_k must lie in V_{k−1} itself
        floor = rtol * scale**nk * max(nb, _C.SCALE_FLOOR)
        if float(np.linalg.norm(_orth_resid(Qprev, v))) > floor:
            return None
        cols.append(np.column_stack(chain[::-1]))  # [A^{n_k-1} b, ..., A b, b]
        sizes.append(nk)
    T = np.column_stack(cols)
    if T.shape[1] != n:
        return None
    return T, sizes


def find_block_form(A, B, blocks=None, rtol: float = NILPOTENT_RTOL,
                    max_inputs: int = 7) -> BlockForm:
    """Detect x = T z and an input order that put (A, B) into the block form of Assumption 2.

    The user's input order is kept when it admits a block form; otherwise the order with
    the best-conditioned T is returned.

    Parameters
    ----------
    A : array_like, shape (n, n)
    B : array_like, shape (n, m)
    blocks : sequence of int, optional
        Only forms with these block sizes count.
    rtol : float, optional
        Relative tolerance of the span tests.
    max_inputs : int, optional
        Largest m tried (all m! input orders are searched).

    Returns
    -------
    BlockForm

    Raises
    ------
    SpecError
        With the reason when no such form exists.
    """
    A, B = _as_AB(A, B)
    n, m = B.shape
    if m > max_inputs:
        raise SpecError(f"B: block-form detection tries all input orders; m = {m} > {max_inputs}")
    rank_b = numerical_rank(B)
    if rank_b < m:
        raise SpecError(f"B: rank(B) = {rank_b} < m = {m}; Assumption 2 needs independent inputs")
    if not is_nilpotent(A, NILPOTENT_RTOL):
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
        if best is None or c < best[0] * (1 - _C.REL_SLACK):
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
    tiny = _C.ROUNDOFF_RTOL * max(1.0, float(np.abs(Az).max()))
    Az[np.abs(Az) < tiny] = 0.0
    Bz[np.abs(Bz) < _C.ROUNDOFF_RTOL] = 0.0
    return BlockForm(T=T, Tinv=Tinv, order=order, blocks=sizes, Az=Az, Bz=Bz, cond=c)


def block_form_hint(A, B, blocks=None) -> str:
    """What to provide when (A, B) is not in block form (used in refusal messages).

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, m)
    blocks : sequence of int, optional
        The block sizes the user gave.

    Returns
    -------
    str
        One line: what to transform, and a detected block form (sizes, input order, T)
        when one exists.
    """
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
    return base + tail + " (homdisc_cli.synthesis.multi.find_block_form(A, B) computes it)"
