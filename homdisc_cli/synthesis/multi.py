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
- the sampled-time schemes of the coupled plant live in :mod:`homdisc_cli.schemes.multi`
  (:func:`~homdisc_cli.schemes.multi.make_multi_scheme`). Each
  input u_i uses only x_i and the block's own A_i, B_i, W_{h,i}, Q_{n_i h,i}
  (``consistent``: equation (40), ``full``: equation (39),
  ``explicit``: u_i(x_i) held over the sample, ``semi_implicit``: the per-block HCS
  comparator); ``continuous`` is the sampling-free coupled closed loop (exact by Q_τ for
  every block that is not driven at the moment, an accurate ODE integration otherwise);
- :func:`~homdisc_cli.certificate.multi.certify_blocks` certifies every block separately
  (Corollary 4: the MIMO scheme is consistent when every block satisfies Theorem 5 and all
  μ_i have the same sign);
- :func:`~homdisc_cli.simulation.simulate.block_metrics` gives per-block settling times of
  a simulated trajectory.

Plants in other coordinates (x = T z with z in block form)
-----------------------------------------------------------
:func:`find_block_form` (in :mod:`homdisc_cli.core.blockform`, re-exported here) detects a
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

from ..core import constants as _C
from ..core.blockform import (
    BlockForm,
    _as_AB,
    block_controllability_violation,
    block_form_hint,
    block_form_violation,
    block_slices,
    find_block_form,
)
from ..core.linalg import is_nilpotent, nilpotency_residual
from ..errors import DesignError, HomdiscError, SpecError
from ..registry import MULTI_SCHEMES
from .design import Design, design_controller

__all__ = [
    "MULTI_SCHEMES",
    "BlockForm",
    "MultiDesign",
    "check_assumption2",
    "find_block_form",
    "block_form_hint",
    "design_blocks",
    "same_sign",
    "block_slices",
]



def check_assumption2(A, B, blocks, nilpotent_tol: float = _C.NILPOTENT_TOL):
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
        if not is_nilpotent(Ai, nilpotent_tol):
            raise DesignError(
                f"block {i + 1}: A_{i + 1} (rows/cols {s.start + 1}..{s.stop}) is not nilpotent "
                f"(residual ‖A_i^n_i‖ = {nilpotency_residual(Ai):.3g}); Assumption 2 needs "
                "nilpotent diagonal blocks"
            )
        out.append((Ai, Bi))
    reason = block_controllability_violation(A, B, blocks)
    if reason:
        raise DesignError(reason)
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
    nilpotent_tol: float = _C.NILPOTENT_TOL,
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
