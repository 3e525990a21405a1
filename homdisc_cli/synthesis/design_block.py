"""SDP-free solution of the linear matrix inequality (10) of Theorem 3 (block method).

The construction of the HCS Toolbox's ``hpc_design`` idea, written out for a single
input: in the chain coordinates of the pair (A0, B) (T = [A0^{n−1}B, …, A0B, B], in
which A0 is the shift, B = e_n and G_d = diag(g_1, …, g_n), g_i = 1 − (n − i)μ), the
upper-left (n−1)×(n−1) part of the equality

    A0 X + X A0ᵀ + B Y + Yᵀ Bᵀ + ρ (G_d X + X G_dᵀ) = 0

does not contain Y and reads X_{i+1,j} + X_{i,j+1} = −ρ (g_i + g_j) X_{ij}
(i, j ≤ n − 1). Going outward along the anti-diagonals it fixes every entry of X from
the diagonal ones, and the leading k×k block of X depends on λ_1 = X_11, …, λ_k = X_kk
only, with λ_k appearing in its (k, k) entry alone. Hence X is built block by block:
each new diagonal entry λ_k is chosen above the two Schur-complement thresholds that
keep the leading blocks of X and of G_d X + X G_dᵀ positive definite,

    λ_k = (1 + γ_k) · max(bᵀ X_{k−1}⁻¹ b, cᵀ S_{k−1}⁻¹ c / (2 g_k)),

and Y follows from the last row of the equality. With λ_1 = 1 the map
(γ_2, …, γ_n) ∈ (0, ∞)^{n−1} → (X, Y) is onto the whole normalized solution set (every
solution has its diagonal above these thresholds), which is what ``homdisc tune``
searches over. No solver is involved; the equality holds to rounding.

Everything is computed in balanced coordinates: X = S X̂ S with S = diag(√X_kk), so
the thresholds are evaluated on the unit-diagonal X̂ (its condition number, not X's,
limits the accuracy).
"""

from __future__ import annotations

import numpy as np

from ..core import constants as _C
from ..errors import DesignError

#: default γ_k (each diagonal entry twice its threshold)
DEFAULT_GAMMA = 1.0


def chain_coordinates(A0: np.ndarray, B: np.ndarray) -> np.ndarray:
    """T = [A0^{n−1}B, …, A0B, B]: T⁻¹A0T is the shift (ones above the diagonal) and
    T⁻¹B = e_n, for a single-input pair with A0 nilpotent and (A0, B) controllable.

    Parameters
    ----------
    A0 : ndarray
        (n, n) nilpotent A + B K0.
    B : ndarray
        (n, 1) input matrix.
    """
    n = A0.shape[0]
    b = np.asarray(B, dtype=float).reshape(n)
    cols = [b]
    for _ in range(n - 1):
        cols.append(A0 @ cols[-1])
    T = np.column_stack(cols[::-1])
    if np.linalg.cond(T) > _C.COND_MAX:
        raise DesignError("design.method block: (A0, B) is not controllable (T is singular)")
    return T


def chain_X(n: int, mu: float, rho: float, gamma) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) in chain coordinates (A0 = shift, B = e_n, G_d = diag(1 − (n−i)μ)) with
    X_11 = 1 and X_kk = (1 + γ_k)·threshold_k (k = 2..n; ``gamma`` has n − 1 entries
    or is a scalar). X ≻ 0 and G_d X + X G_dᵀ ≻ 0 by construction.

    Parameters
    ----------
    n : int
        Chain length.
    mu : float
        Homogeneity degree μ.
    rho : float
        Convergence rate ρ > 0.
    gamma : float or sequence of float
        The member of the family, γ ∈ (0, ∞)^{n−1} (a scalar: all equal).
    """
    gamma = np.broadcast_to(np.asarray(gamma, dtype=float), (max(n - 1, 0),))
    if np.any(~(gamma > 0)) or not np.all(np.isfinite(gamma)):
        raise DesignError("design.method block: every gamma must be a positive number")
    g = 1.0 - mu * (n - 1 - np.arange(n))  # diag(G_d), g_n = 1
    X = np.zeros((n, n))
    X[0, 0] = 1.0
    for k in range(1, n):
        # column k (0-based) from column k − 1 by the equations (i, k − 1), i < k:
        # X[i+1, k−1] + X[i, k] = −ρ(g_i + g_{k−1}) X[i, k−1]  (i = k − 1: 2 X[k−1, k])
        X[k - 1, k] = -rho * g[k - 1] * X[k - 1, k - 1]
        for i in range(k - 1):
            X[i, k] = -rho * (g[i] + g[k - 1]) * X[i, k - 1] - X[i + 1, k - 1]
        X[k, :k] = X[:k, k]
        thr = _threshold(X, g, k)
        if not (thr > 0 and np.isfinite(thr)):
            raise DesignError("design.method block: a diagonal threshold is not a positive "
                              f"finite number ({thr:.3g})")
        X[k, k] = (1.0 + gamma[k - 1]) * thr
    return X, chain_Y(X, g, rho)


def _threshold(X: np.ndarray, g: np.ndarray, k: int) -> float:
    """The smallest X[k, k] (0-based) for which the leading (k+1)×(k+1) blocks of X and
    of G_dX + XG_dᵀ are positive definite (given the leading k×k blocks are)."""
    Xk = X[:k, :k]
    b = X[:k, k]
    Gk = (g[:k, None] + g[None, :k]) * Xk
    c = (g[:k] + g[k]) * b
    return max(_schur(Xk, b), _schur(Gk, c) / (2.0 * g[k]))


def chain_gamma(Xc: np.ndarray, mu: float) -> np.ndarray:
    """The inverse of :func:`chain_X`: γ_k = X_kk / threshold_k − 1 (k = 2..n) of a
    solution X (chain coordinates, any positive scale). All γ_k > 0 for a solution with
    X ≻ 0 and G_dX + XG_dᵀ ≻ 0."""
    X = np.asarray(Xc, dtype=float)
    X = 0.5 * (X + X.T) / X[0, 0]
    n = X.shape[0]
    g = 1.0 - mu * (n - 1 - np.arange(n))
    return np.array([X[k, k] / _threshold(X, g, k) - 1.0 for k in range(1, n)])


def _schur(M: np.ndarray, b: np.ndarray) -> float:
    """bᵀ M⁻¹ b for M ≻ 0, evaluated on the unit-diagonal scaling of M."""
    d = np.sqrt(np.diag(M))
    Mh = M / np.outer(d, d)
    bh = b / d
    L = np.linalg.cholesky(Mh)
    w = np.linalg.solve(L, bh)
    return float(w @ w)


def chain_Y(X: np.ndarray, g: np.ndarray, rho: float) -> np.ndarray:
    """Y (1×n) from the last row of the equality, chain coordinates:
    Y_j = −[A0X + XA0ᵀ + ρ(G_dX + XG_dᵀ)]_{n,j} for j < n and half of it for j = n.

    Parameters
    ----------
    X : ndarray
        (n, n) X of :func:`chain_X`.
    g : ndarray
        Diagonal of the chain's dilation generator G_d.
    rho : float
        Convergence rate ρ > 0.
    """
    n = X.shape[0]
    R = np.zeros((n, n))
    R[:-1, :] += X[1:, :]  # (A0 X)_{ij} = X_{i+1, j}
    R[:, :-1] += X[:, 1:]  # (X A0ᵀ)_{ij} = X_{i, j+1}
    R += rho * (g[:, None] + g[None, :]) * X
    Y = -R[n - 1, :].copy()
    Y[n - 1] *= 0.5
    return Y.reshape(1, n)


def block_XY(A0: np.ndarray, B: np.ndarray, Gd: np.ndarray, mu: float, rho: float,
             gamma=DEFAULT_GAMMA) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) solving the equality of (10) with X ≻ 0, G_dX + XG_dᵀ ≻ 0, no solver.

    Single input only (multi-input plants in block form are designed block by block).
    ``gamma``: scalar or n − 1 positive numbers (how far each diagonal entry lies above
    its threshold; see the module docstring). X is returned with X_11 of the chain
    coordinates equal to 1 (the caller normalizes).

    Parameters
    ----------
    A0 : ndarray
        (n, n) matrix A + B K0 (nilpotent).
    B : ndarray
        (n, 1) input matrix.
    Gd : ndarray
        (n, n) generator of the dilation.
    mu : float
        Homogeneity degree μ.
    rho : float
        Convergence rate ρ > 0.
    gamma : float or sequence of float, optional
        The member of the solution family (scalar or n − 1 positive numbers; default 1).
    """
    A0 = np.asarray(A0, dtype=float)
    n = A0.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    if B.shape[1] != 1:
        raise DesignError("design.method block: single input only (multi-input: per block)")
    T = chain_coordinates(A0, B)
    Xc, Yc = chain_X(n, float(mu), float(rho), gamma)
    X = T @ Xc @ T.T
    Y = Yc @ T.T
    return 0.5 * (X + X.T), Y


__all__ = ["block_XY", "chain_X", "chain_Y", "chain_coordinates", "DEFAULT_GAMMA"]
