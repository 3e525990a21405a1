"""Small linear-algebra helpers shared by the numeric core (no I/O)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ..errors import DesignError, SpecError
from . import constants as _C

__all__ = [
    "RANK_RTOL",
    "numerical_rank",
    "controllability_index",
    "ctrb_index",
    "nilpotency_residual",
    "is_nilpotent",
    "spd_sqrt",
    "p_opnorm",
    "norm2",
    "sym",
    "state_space",
]

#: rank test of the controllability matrix: singular values below RANK_RTOL·σ_max (after
#: scaling every column to unit norm) count as zero
RANK_RTOL = 1e-9


def numerical_rank(M: npt.ArrayLike, rtol: float = RANK_RTOL) -> int:
    """The rank of ``M`` as every rank test of homdisc counts it: the columns scaled to unit
    norm (so the answer does not change when one input or one state is rescaled), then the
    singular values above ``rtol`` times the largest.

    Parameters
    ----------
    M : array_like
        (p, q) matrix.
    rtol : float, optional
        Relative threshold (default :data:`RANK_RTOL`).

    Returns
    -------
    int

    Examples
    --------
    >>> numerical_rank([[1.0, 0.0], [0.0, 1e-12]])  # a tiny but independent column
    2
    """
    M = np.asarray(M, dtype=float)
    if M.size == 0:
        return 0
    norms = np.linalg.norm(M, axis=0)
    norms[~(norms > 0)] = 1.0
    s = np.linalg.svd(M / norms, compute_uv=False)
    return int(np.sum(s > rtol * max(s[0], _C.SCALE_FLOOR))) if s[0] > 0 else 0


def controllability_index(A: npt.ArrayLike, B: npt.ArrayLike) -> tuple[int | None, int]:
    """Controllability index and rank of the pair (A, B).

    The rank test is relative (see :data:`RANK_RTOL`), so rounded user matrices and
    badly scaled pairs are judged alike.

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    B : array_like
        (n, m) input matrix.

    Returns
    -------
    n_tilde : int or None
        The smallest k with rank[B, AB, …, A^{k−1}B] = n (None if there is none).
    rank : int
        The rank of [B, AB, …, A^{n−1}B].

    Raises
    ------
    OverflowError
        When A or B is not finite.

    Examples
    --------
    >>> controllability_index([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]])
    (2, 2)
    """
    # The columns are scaled to unit norm, so the answer does not change when A is scaled:
    # A is divided by its largest entry first (no overflow however large A is). The rank is
    # monotone in k: one SVD of the full matrix and a bisection on k (O(n³ log n), not n
    # SVDs of growing size).
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise OverflowError("entries too large: A or B is not finite")
    amax = float(np.max(np.abs(A))) if A.size else 0.0
    As = A / amax if amax > 0 else A
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(As @ blocks[-1])
    m = B.shape[1]

    def rank_of(k: int) -> int:
        return numerical_rank(np.hstack(blocks[:k]))

    full = rank_of(n)
    if full < n:
        return None, full
    lo, hi = 1, n  # rank_of(hi) == n; rank_of(lo) < n unless lo answers
    if m * lo >= n and rank_of(lo) == n:
        return lo, n
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if m * mid >= n and rank_of(mid) == n:
            hi = mid
        else:
            lo = mid
    return hi, n


def ctrb_index(A: npt.ArrayLike, B: npt.ArrayLike) -> int | None:
    """ñ, the smallest k with rank[B, AB, ..., A^{k-1}B] = n (Theorem 3, item 1).

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    B : array_like
        (n, m) input matrix.

    Returns
    -------
    int or None
        ñ, or None when (A, B) is not controllable (or the powers overflow).
    """
    try:
        return controllability_index(A, B)[0]
    except OverflowError:
        return None


def nilpotency_residual(A: npt.ArrayLike) -> float:
    """‖A^n‖ / max(‖A‖, 1)^n: zero exactly when A is nilpotent.

    Parameters
    ----------
    A : array_like
        (n, n) matrix.

    Returns
    -------
    float
        The relative residual (spectral norms).
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    scale = max(np.linalg.norm(A, 2), 1.0)
    return float(np.linalg.norm(np.linalg.matrix_power(A / scale, n), 2))


def is_nilpotent(A: npt.ArrayLike, tol: float = _C.NILPOTENT_TOL) -> bool:
    """Nilpotency test tolerant to rounded user input (A^n ≈ 0 relative to ‖A‖^n).

    Parameters
    ----------
    A : array_like
        (n, n) matrix.
    tol : float
        Largest accepted :func:`nilpotency_residual`.

    Returns
    -------
    bool
    """
    return nilpotency_residual(A) <= tol


def spd_sqrt(P: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(P^{1/2}, P^{-1/2}) of a symmetric positive definite matrix.

    Parameters
    ----------
    P : array_like
        (n, n) symmetric positive definite matrix (symmetrized first).

    Returns
    -------
    root, inverse_root : ndarray
        The symmetric square root and its inverse.

    Raises
    ------
    DesignError
        When P is not positive definite.
    """
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    w, U = np.linalg.eigh(P)
    if w[0] <= 0:
        raise DesignError(f"matrix is not positive definite (smallest eigenvalue {w[0]:.3g})")
    s = np.sqrt(w)
    return (U * s) @ U.T, (U / s) @ U.T


def p_opnorm(M: npt.ArrayLike, P: npt.ArrayLike) -> float:
    """Operator norm induced by ‖x‖ = sqrt(xᵀPx): ‖P^{1/2} M P^{-1/2}‖₂.

    (A design's :meth:`~homdisc_cli.core.dilation.Dilation.opnorm` is the batched version
    with P^{±1/2} precomputed.)

    Parameters
    ----------
    M : array_like
        (n, n) matrix.
    P : array_like
        (n, n) symmetric positive definite weight.

    Returns
    -------
    float
    """
    Ph, Pmh = spd_sqrt(P)
    return float(np.linalg.norm(Ph @ M @ Pmh, 2))


def norm2(X: npt.ArrayLike, axis: int = -1):
    """Euclidean norm along ``axis`` without overflow or underflow near the float limits.

    Scaled by max|x_i|; inf only when the norm itself exceeds the range, NaN propagates.

    Parameters
    ----------
    X : array_like
        Vector or array.
    axis : int
        The axis of the vectors.

    Returns
    -------
    float or ndarray
        The norms (a float for a 1-D input).
    """
    X = np.asarray(X, dtype=float)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        m = np.max(np.abs(X), axis=axis, keepdims=True)
        safe = np.where((m > 0) & np.isfinite(m), m, 1.0)
        r = np.sqrt(np.sum((X / safe) ** 2, axis=axis, keepdims=True)) * safe
        r = np.where(np.isfinite(m), r, m)
        r = np.where(m == 0, 0.0, r)
    return np.squeeze(r, axis=axis) if X.ndim else float(r)


def sym(M: np.ndarray) -> np.ndarray:
    """The symmetric part (M + Mᵀ)/2.

    Parameters
    ----------
    M : ndarray
        Square matrix.

    Returns
    -------
    ndarray
    """
    return 0.5 * (M + M.T)


def state_space(A, B=None) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) as float arrays from a matrix pair, or from a state-space object in ``A``
    (duck-typed: anything with ``.A`` and ``.B``, e.g. a python-control ``StateSpace``;
    python-control itself is not needed) when ``B`` is None. B of shape (n,) is a column.

    Parameters
    ----------
    A : array_like or state-space object
        The (n, n) state matrix, or an object with ``.A`` and ``.B``.
    B : array_like, optional
        The (n, m) input matrix (omitted for a state-space object).

    Returns
    -------
    (ndarray, ndarray)
        A (n, n) and B (n, m) as float arrays.

    Raises
    ------
    SpecError
        B missing for a matrix A, a discrete-time state-space object (``dt`` not 0 or
        None: homdisc discretizes the continuous plant itself), or A not square.
    """
    if B is None:
        if not (hasattr(A, "A") and hasattr(A, "B")):
            raise SpecError(
                "B is missing: give the pair (A, B), or a state-space object with .A and .B "
                "(e.g. control.ss(A, B, C, D))"
            )
        dt = getattr(A, "dt", 0)
        # python-control: dt = 0 continuous, None unspecified, True or h > 0 discrete
        if dt is not None and not (dt is False or (not isinstance(dt, bool) and dt == 0)):
            raise SpecError(
                f"dt: the state-space object is discrete-time (dt = {dt}); homdisc needs the "
                "continuous plant x' = Ax + Bu (it discretizes it itself with the spec's h): "
                "pass the system before control.c2d"
            )
        A, B = A.A, A.B
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise SpecError(f"A: must be a square matrix, got shape {A.shape}")
    B = np.asarray(B, dtype=float)
    if B.ndim == 1:
        B = B.reshape(-1, 1)
    return A, B
