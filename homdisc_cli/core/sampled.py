"""The sampled-data matrices of the plant and of the consistent closed loop (no I/O).

- zero-order hold (equation (18)): A_h = e^{hA}, B_h = ∫₀ʰ e^{sA} B ds;
- W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] (equation (20)), its inverse (exact rational for an
  integrator chain), and the closed-loop matrices of the consistent scheme
  (:func:`closed_loop_matrices`).

One home for W_h and the ZOH: the schemes (:mod:`homdisc_cli.schemes.sampling`), the flow,
the certificate kernel and the exporter read them from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import expm

from ..errors import DesignError
from . import constants as _C

__all__ = [
    "zoh",
    "zoh_integral",
    "controllability_Wh",
    "ClosedLoopMatrices",
    "w1_solve_expB",
    "w1_inverse",
    "closed_loop_matrices",
]


def zoh(A: npt.ArrayLike, B: npt.ArrayLike, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order hold (A_h, B_h) of equation (18), from one expm of the augmented matrix.

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    B : array_like
        (n, m) input matrix.
    h : float
        Sampling period.

    Returns
    -------
    Ah, Bh : ndarray
        e^{hA} (n, n) and ∫₀ʰ e^{sA} ds B (n, m).

    Examples
    --------
    >>> Ah, Bh = zoh([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0]], 0.5)
    >>> [round(v, 12) for v in Bh.ravel()]
    [0.125, 0.5]
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


def zoh_integral(A: npt.ArrayLike, h: float) -> np.ndarray:
    """∫₀ʰ e^{sA} ds, the one-sample effect of a constant additive perturbation.

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    h : float
        Interval length.

    Returns
    -------
    ndarray
        (n, n).
    """
    n = np.asarray(A).shape[0]
    return zoh(A, np.eye(n), h)[1]


def controllability_Wh(Ah: np.ndarray, Bh: np.ndarray) -> np.ndarray:
    """W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] of equation (20).

    Parameters
    ----------
    Ah : ndarray
        (n, n) sampled state matrix.
    Bh : ndarray
        (n, m) sampled input matrix.

    Returns
    -------
    ndarray
        (n, n·m).
    """
    n = Ah.shape[0]
    cols, c = [], Bh
    for _ in range(n):
        cols.append(c)
        c = Ah @ c
    return np.hstack(cols)


@dataclass(frozen=True)
class ClosedLoopMatrices:
    """The matrices of the consistent discretization at one step h (single input).

    Parameters
    ----------
    Ah : ndarray
        e^{hA}.
    Bh : ndarray
        ∫₀ʰ e^{sA} ds B.
    Wh : ndarray
        [B_h, A_hB_h, …, A_h^{n−1}B_h].
    Wh_inv : ndarray
        W_h⁻¹.
    W1 : ndarray or None
        W_h at h = 1 (None outside Assumption 1).
    Ahn : ndarray
        A_hⁿ.
    wn : ndarray
        e_nᵀW_h⁻¹.
    wnAhn : ndarray
        e_nᵀW_h⁻¹A_hⁿ.
    Lh : ndarray
        B_h e_nᵀW_h⁻¹ (equation (24)).
    Fh : ndarray
        A_h − L_hA_hⁿ (equation (24)).
    """

    Ah: np.ndarray
    Bh: np.ndarray
    Wh: np.ndarray
    Wh_inv: np.ndarray
    W1: np.ndarray | None
    Ahn: np.ndarray
    wn: np.ndarray
    wnAhn: np.ndarray
    Lh: np.ndarray
    Fh: np.ndarray


def _rational_chain_data(A, B):
    """(W_1, W_1⁻¹, [A^k B / 1]) in exact rationals (fractions.Fraction) for doubles A, B
    taken as exact, or None unless Aⁿ = 0 exactly (then e^{tA} = Σ_{k<n} t^k A^k/k! is a
    finite sum and every quantity below is rational)."""
    from fractions import Fraction

    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    b = np.asarray(B, dtype=float).reshape(n)
    Aq = [[Fraction(float(v)) for v in row] for row in A]
    bq = [Fraction(float(v)) for v in b]

    def matvec(M, v):
        return [sum((M[i][j] * v[j] for j in range(n)), Fraction(0)) for i in range(n)]

    AkB = [bq]  # A^k B
    for _ in range(n):
        AkB.append(matvec(Aq, AkB[-1]))
    if any(v != 0 for v in AkB[n]):  # Aⁿ B ≠ 0 (then Aⁿ ≠ 0)
        return None
    P = [[Fraction(int(i == j)) for j in range(n)] for i in range(n)]
    for _ in range(n):
        P = [[sum((P[i][k] * Aq[k][j] for k in range(n)), Fraction(0)) for j in range(n)]
             for i in range(n)]
    if any(v != 0 for row in P for v in row):
        return None
    fact = [1]
    for k in range(1, n + 2):
        fact.append(fact[-1] * k)
    # e^{A} = Σ A^k/k!, B_1 = Σ A^k B/(k+1)!, columns A_1^j B_1 = Σ_k A^k B (j+1)^{k+1}−j^{k+1}
    # /(k+1)! (the ZOH of step 1 applied j times: ∫_j^{j+1} e^{tA}dt B)
    cols = []
    for j in range(n):
        c = [Fraction(0)] * n
        for k in range(n):
            f = Fraction((j + 1) ** (k + 1) - j ** (k + 1), fact[k + 1])
            for i in range(n):
                c[i] += f * AkB[k][i]
        cols.append(c)
    W = [[cols[j][i] for j in range(n)] for i in range(n)]
    # Gauss–Jordan in exact arithmetic
    M = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(W)]
    for c in range(n):
        p = next((r for r in range(c, n) if M[r][c] != 0), None)
        if p is None:
            return None
        M[c], M[p] = M[p], M[c]
        piv = M[c][c]
        M[c] = [v / piv for v in M[c]]
        for r in range(n):
            if r != c and M[r][c] != 0:
                f = M[r][c]
                M[r] = [a - f * b_ for a, b_ in zip(M[r], M[c], strict=True)]
    Winv = [row[n:] for row in M]
    # the integrand rows W_1⁻¹e^{tA}B = Σ_k t^k/k!·W_1⁻¹A^kB as integer coefficients over
    # one common denominator (w1_solve_expB evaluates them exactly in integers)
    import math as _m

    WA = [[sum((Winv[i][j] * AkB[k][j] for j in range(n)), Fraction(0)) / fact[k]
           for i in range(n)] for k in range(n)]
    den = 1
    for row in WA:
        for v in row:
            den = den * v.denominator // _m.gcd(den, v.denominator)
    C = [[int(v * den) for v in row] for row in WA]
    return W, Winv, AkB[:n], fact, (C, den)


def _rational_data_of(design):
    """The exact-rational data of :func:`_rational_chain_data`, cached on the design (None:
    A is not exactly nilpotent)."""
    data = getattr(design, "_w1_rational", False)
    if data is False:
        data = _rational_chain_data(design.A, design.B)
        try:
            object.__setattr__(design, "_w1_rational", data)
        except (AttributeError, TypeError):
            pass
    return data


def w1_solve_expB(design, t) -> np.ndarray:
    """W_1⁻¹e^{t_j A}B for the times t (q,) -> (q, n): the integrand rows of the
    quadrature form (t = n − σ_j). Computed in exact rationals and rounded once when A is
    exactly nilpotent (W_1 is ill-conditioned for long chains: a float solve loses
    cond(W_1)·eps, 4e-8 for n = 12), else by a float solve.

    Parameters
    ----------
    design : Design
        A single-input design under Assumption 1.
    t : array_like
        (q,) times.

    Returns
    -------
    ndarray
        (q, n).
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    data = _rational_data_of(design)
    if data is None:  # A nilpotent only to rounding: the truncated series, a float solve
        n = design.n
        A = np.asarray(design.A, dtype=float)
        AkB = np.stack([np.linalg.matrix_power(A, k) @ design.B[:, 0] / math.factorial(k)
                        for k in range(n)])
        W1 = controllability_Wh(*zoh(design.A, design.B, 1.0))
        return np.linalg.solve(W1, (np.power.outer(t, np.arange(n)) @ AkB).T).T
    from fractions import Fraction

    n = design.n
    C, den = data[4]  # integer coefficients: W_1⁻¹A^kB/k! = C[k][i]/den
    out = np.empty((t.size, n))
    for a, tj in enumerate(t):
        p, q = float(tj).as_integer_ratio()  # t = p/q exactly (q a power of 2)
        qp = [1]
        for _ in range(n - 1):
            qp.append(qp[-1] * q)
        scale = qp[n - 1] * den
        for i in range(n):  # Horner in integers: Σ_k C_k p^k q^{n−1−k}
            acc = C[n - 1][i]
            for k in range(n - 2, -1, -1):
                acc = acc * p + C[k][i] * qp[n - 1 - k]
            out[a, i] = float(Fraction(acc, scale))  # rounded once
    return out


def w1_inverse(design) -> np.ndarray | None:
    """W_1⁻¹ rounded once from exact rationals when A is exactly nilpotent, else None.

    Parameters
    ----------
    design : Design
        A single-input design.

    Returns
    -------
    ndarray or None
        (n, n).
    """
    data = _rational_data_of(design)
    if data is None:
        return None
    try:
        return np.array([[float(v) for v in row] for row in data[1]])
    except OverflowError:  # an entry beyond the double range: the float solve decides
        return None


def closed_loop_matrices(design, h: float) -> ClosedLoopMatrices:
    """The :class:`ClosedLoopMatrices` of ``design`` at the step ``h``.

    Under Assumption 1, W_h⁻¹ = W_1⁻¹ d_*(−ln h) with d_* the dilation of generator
    I − G0 (Lemma 5): a well-conditioned inverse even for tiny h.

    Parameters
    ----------
    design : Design
        A single-input design.
    h : float
        Sampling step, > 0.

    Returns
    -------
    ClosedLoopMatrices

    Raises
    ------
    DesignError
        When W_h is singular to working precision (outside Assumption 1).
    """
    n = design.n
    Ah, Bh = zoh(design.A, design.B, h)
    Wh = controllability_Wh(Ah, Bh)
    W1 = None
    if design.assumption1:
        W1 = controllability_Wh(*zoh(design.A, design.B, 1.0))
        W1i = w1_inverse(design)  # exact-rational W_1⁻¹ rounded once (A exactly nilpotent)
        Dh = expm(-np.log(h) * (np.eye(n) - design.G0))
        if W1i is None and not np.linalg.cond(W1) < _C.COND_MAX_W:
            raise DesignError("W_1 is singular to working precision (the pair (A, B) is "
                              "not controllable in double precision: rescale A or B)")
        Wh_inv = W1i @ Dh if W1i is not None else np.linalg.solve(W1, Dh)
    else:
        if np.linalg.cond(Wh) > _C.COND_MAX_W:
            raise DesignError("W_h is singular to working precision (uncontrollable sampled pair)")
        Wh_inv = np.linalg.inv(Wh)
    Ahn = np.linalg.matrix_power(Ah, n)
    wn = Wh_inv[-1].copy()
    Lh = np.outer(Bh[:, 0], wn)
    return ClosedLoopMatrices(Ah=Ah, Bh=Bh, Wh=Wh, Wh_inv=Wh_inv, W1=W1, Ahn=Ahn, wn=wn,
                              wnAhn=wn @ Ahn, Lh=Lh, Fh=Ah - Lh @ Ahn)


