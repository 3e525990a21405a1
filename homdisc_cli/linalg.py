"""Small linear-algebra helpers shared by the numeric core (no I/O)."""

from __future__ import annotations

import numpy as np

from .errors import DesignError


def ctrb_blocks(A: np.ndarray, B: np.ndarray, k: int) -> np.ndarray:
    """Return [B, AB, ..., A^{k-1}B]."""
    cols = [B]
    for _ in range(k - 1):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def ctrb_index(A: np.ndarray, B: np.ndarray, tol: float | None = None) -> int | None:
    """ñ: the smallest k with rank[B, AB, ..., A^{k-1}B] = n (thm:hom_control, item 1).

    Returns ``None`` when the pair (A, B) is not controllable.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n = A.shape[0]
    for k in range(1, n + 1):
        C = ctrb_blocks(A, B, k)
        if np.linalg.matrix_rank(C, tol=tol) == n:
            return k
    return None


def nilpotency_residual(A: np.ndarray) -> float:
    """‖A^n‖ / max(‖A‖, 1)^n: zero exactly when A is nilpotent."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    scale = max(np.linalg.norm(A, 2), 1.0)
    return float(np.linalg.norm(np.linalg.matrix_power(A / scale, n), 2))


def is_nilpotent(A: np.ndarray, tol: float = 1e-6) -> bool:
    """Nilpotency test tolerant to rounded user input (A^n ≈ 0 relative to ‖A‖^n)."""
    return nilpotency_residual(A) <= tol


def spd_sqrt(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P^{1/2}, P^{-1/2}) of a symmetric positive definite matrix."""
    P = 0.5 * (np.asarray(P, dtype=float) + np.asarray(P, dtype=float).T)
    w, U = np.linalg.eigh(P)
    if w[0] <= 0:
        raise DesignError(f"matrix is not positive definite (smallest eigenvalue {w[0]:.3g})")
    s = np.sqrt(w)
    return (U * s) @ U.T, (U / s) @ U.T


def p_opnorm(M: np.ndarray, P: np.ndarray) -> float:
    """Operator norm induced by ‖x‖ = sqrt(xᵀPx): ‖P^{1/2} M P^{-1/2}‖₂."""
    Ph, Pmh = spd_sqrt(P)
    return float(np.linalg.norm(Ph @ M @ Pmh, 2))


def sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)
