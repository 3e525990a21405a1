"""Continuous-time homogeneous feedback, equation (11).

u(x) = K0 x + ‖x‖_d^{1+μ} K d(−ln‖x‖_d) x, with u(0) = 0.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from .constants import EXP_MAX

__all__ = [
    "continuous_control",
    "continuous_control1",
    "gain_matrix",
]


def continuous_control(design, x: npt.ArrayLike) -> np.ndarray:
    """u(x) of equation (11), batched.

    Computed as K0 x + exp((1+μ)s) K y with s = ln‖x‖_d and y = d(−s)x (‖y‖ = 1),
    so no intermediate overflows; u(0) = 0.

    Parameters
    ----------
    design : Design
        The homogeneous design (K0, K, μ and the dilation).
    x : array_like
        One state (n,) or a batch (N, n).

    Returns
    -------
    ndarray
        (m,) or (N, m).
    """
    x = np.asarray(x, dtype=float)
    single = x.ndim == 1
    X = np.atleast_2d(x)
    s, y = design.dil.lognorm(X, return_projection=True)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        # 0 for x = 0 (s = -inf) when mu > -1; nan for mu = -1 (0·inf), replaced below
        scale = np.exp((1.0 + design.mu) * s)
    scale = np.where(np.isfinite(s), scale, 0.0)
    u = X @ design.K0.T + scale[:, None] * (y @ design.K.T)
    return u[0] if single else u


def continuous_control1(design, x: npt.ArrayLike) -> np.ndarray:
    """Single-state fast path of :func:`continuous_control` (same formula, with
    :meth:`~homdisc_cli.core.dilation.Dilation.lognorm1`).

    Parameters
    ----------
    design : Design
        The homogeneous design.
    x : array_like
        One state (n,).

    Returns
    -------
    ndarray
        (m,).
    """
    x = np.asarray(x, dtype=float)
    s, y = design.dil.lognorm1(x)
    if not math.isfinite(s):
        return design.K0 @ x
    e = (1.0 + design.mu) * s
    scale = math.exp(e) if e < EXP_MAX else math.inf
    with np.errstate(over="ignore", invalid="ignore"):
        return design.K0 @ x + scale * (design.K @ y)


def gain_matrix(design, x: npt.ArrayLike) -> np.ndarray:
    """K_x = K0 + ‖x‖_d^{1+μ} K d(−ln‖x‖_d), so that u(x) = K_x x.

    Parameters
    ----------
    design : Design
        The homogeneous design.
    x : array_like
        One state (n,) or a batch (N, n).

    Returns
    -------
    ndarray
        (m, n), or (N, m, n) for a batch.
    """
    x = np.asarray(x, dtype=float)
    dil = design.dil
    if x.ndim == 1:  # one state: the scalar norm path
        s = dil.lognorm(x)
        if not math.isfinite(s):
            return design.K0.copy()
        e = (1.0 + design.mu) * s
        with np.errstate(over="ignore", invalid="ignore"):
            return design.K0 + (math.exp(e) if e < EXP_MAX else math.inf) * (design.K @ dil.d(-s))
    s = dil.lognorm(x)
    fin = np.isfinite(s)
    s_safe = np.where(fin, s, 0.0)
    with np.errstate(over="ignore", under="ignore", invalid="ignore"):
        scale = np.where(fin, np.exp((1.0 + design.mu) * s_safe), 0.0)
        return design.K0[None] + scale[:, None, None] * np.einsum("ij,kjl->kil", design.K,
                                                                   dil.d(-s_safe))
