"""Small ball-arithmetic helpers on python-flint's ``arb`` / ``arb_mat`` (Arb library).

Every function here returns enclosures: a ball (or a matrix of balls) that contains the
exact value for every input in the input balls. Floats enter exactly (a double is an
exact ``arb``). No I/O.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
from flint import arb, arb_mat, ctx, fmpq, fmpq_mat

from ..core import constants as _C


@contextlib.contextmanager
def precision(bits: int):
    """Work at ``bits`` bits of precision inside the block (restores the old value).

    Parameters
    ----------
    bits : int
        Working precision of Arb (python-flint's ``ctx.prec``) inside the block.
    """
    old = ctx.prec
    ctx.prec = int(bits)
    try:
        yield
    finally:
        ctx.prec = old

#: the relative enlargements a float estimate is tried with, smallest first, until the
#: ball-arithmetic test it feeds passes (a tighter bound when the first one already does)
SLACK_LADDER = (1e-12, 1e-9, 1e-6, 1e-3)
#: the same, ending wider (for bounds whose estimate may be far off)
WIDE_SLACK_LADDER = (*SLACK_LADDER, 1e-1)
#: fractions a float estimate is shrunk by, smallest first (lower bounds)
SHRINK_LADDER = (1e-9, 1e-6, 1e-3)


def mat(a) -> arb_mat:
    """An exact arb_mat from a float array (each double is represented exactly).

    Parameters
    ----------
    a : array_like
        A float scalar, vector (one row) or matrix.

    Returns
    -------
    arb_mat
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    return arb_mat([[arb(float(v)) for v in row] for row in a])


def eye(n: int) -> arb_mat:
    """The exact identity matrix.

    Parameters
    ----------
    n : int
        Size.

    Returns
    -------
    arb_mat
    """
    return arb_mat([[arb(1) if i == j else arb(0) for j in range(n)] for i in range(n)])


def zeros(r: int, c: int) -> arb_mat:
    """The exact zero matrix.

    Parameters
    ----------
    r, c : int
        Rows and columns.

    Returns
    -------
    arb_mat
    """
    return arb_mat(r, c)


def interval(lo: float, hi: float) -> arb:
    """The ball [lo, hi] (a superset; exact endpoints are inside).

    Parameters
    ----------
    lo, hi : float
        The endpoints, lo ≤ hi.

    Returns
    -------
    arb
    """
    lo, hi = float(lo), float(hi)
    if lo == hi:
        return arb(lo)
    return arb(lo).union(arb(hi))


def mid(M: arb_mat) -> np.ndarray:
    """Midpoints as a float array.

    Parameters
    ----------
    M : arb_mat
        A matrix of balls.

    Returns
    -------
    ndarray
    """
    return np.array([[float(M[i, j].mid()) for j in range(M.ncols())] for i in range(M.nrows())])


def rad(M: arb_mat) -> np.ndarray:
    """Radii as a float array (rounded up).

    Parameters
    ----------
    M : arb_mat
        A matrix of balls.

    Returns
    -------
    ndarray
    """
    return np.array([[float(M[i, j].rad()) * (1 + 2**-40) for j in range(M.ncols())]
                     for i in range(M.nrows())])


def upper(x: arb) -> float:
    """A float ≥ every point of the ball.

    Parameters
    ----------
    x : arb
        A ball.

    Returns
    -------
    float
    """
    u = float(x.upper())
    if not math.isfinite(u) or arb(u) >= x:
        return u
    return math.nextafter(u, math.inf)


def lower(x: arb) -> float:
    """A float ≤ every point of the ball.

    Parameters
    ----------
    x : arb
        A ball.

    Returns
    -------
    float
    """
    v = float(x.lower())
    if not math.isfinite(v) or arb(v) <= x:
        return v
    return math.nextafter(v, -math.inf)


def finite(M: arb_mat) -> bool:
    """Whether every entry is a finite ball.

    Parameters
    ----------
    M : arb_mat
        A matrix of balls.

    Returns
    -------
    bool
    """
    return all(M[i, j].is_finite() for i in range(M.nrows()) for j in range(M.ncols()))


def is_exact_zero(M: arb_mat) -> bool:
    """True iff every entry is the exact number 0 (a proof that the matrix is 0).

    Parameters
    ----------
    M : arb_mat
        A matrix of balls.

    Returns
    -------
    bool
    """
    return all(M[i, j].is_zero() for i in range(M.nrows()) for j in range(M.ncols()))


def sym(M: arb_mat) -> arb_mat:
    """(M + Mᵀ)/2: an enclosure of a symmetric matrix known to lie in M stays valid.

    Parameters
    ----------
    M : arb_mat
        A square matrix of balls.

    Returns
    -------
    arb_mat
    """
    return (M + M.transpose()) * arb(0.5)


def ldl_pivots(S: arb_mat) -> list[arb]:
    """Pivots d_1..d_n of the LDLᵀ factorization (no pivoting) of the symmetric matrix
    enclosure S, in ball arithmetic. If every pivot is certainly > 0, every symmetric
    matrix in S is positive definite (Sylvester: the pivots are ratios of leading minors).
    Stops (returns the pivots so far) at the first pivot that is not certainly > 0.

    Parameters
    ----------
    S : arb_mat
        A symmetric matrix enclosure.

    Returns
    -------
    list of arb
    """
    n = S.nrows()
    L = [[arb(0)] * n for _ in range(n)]
    d: list[arb] = []
    for j in range(n):
        s = S[j, j]
        for k in range(j):
            s -= L[j][k] * L[j][k] * d[k]
        d.append(s)
        if not s > 0:
            return d
        for i in range(j + 1, n):
            t = S[i, j]
            for k in range(j):
                t -= L[i][k] * L[j][k] * d[k]
            L[i][j] = t / s
    return d


def is_pd(S: arb_mat) -> bool:
    """Proof that every symmetric matrix in the enclosure S is positive definite.

    Parameters
    ----------
    S : arb_mat
        A square matrix enclosure (symmetrized first).

    Returns
    -------
    bool
        True only when proven; False means "not proven", not "indefinite".
    """
    d = ldl_pivots(sym(S))
    return len(d) == S.nrows() and all(p > 0 for p in d)


def pd_lower_bound(S: arb_mat) -> float | None:
    """A proven lower bound t ≥ 0 of λ_min over the symmetric matrices in S (S − tI ≻ 0
    proven by LDLᵀ), or None if positive definiteness could not be proven.

    t is chosen from the float eigenvalues of the midpoint minus the radius (Weyl:
    |λ(S) − λ(mid S)| ≤ ‖rad S‖_F), then proven; t = 0 is tried if that fails.

    Parameters
    ----------
    S : arb_mat
        A square matrix enclosure (symmetrized first).

    Returns
    -------
    float or None
    """
    S = sym(S)
    n = S.nrows()
    m = mid(S)
    r = float(np.linalg.norm(rad(S)))
    lam = float(np.linalg.eigvalsh(0.5 * (m + m.T))[0])
    for t in (lam - 1.05 * r - SLACK_LADDER[0] * abs(lam), 0.5 * lam - r, lam / 8, lam / 64,
              lam / 2**10, lam / 2**16):
        if t > 0 and is_pd(S - eye(n) * arb(t)):
            return t
    if is_pd(S):
        return 0.0
    return None


def neg_direction(S: arb_mat) -> tuple[np.ndarray, arb] | None:
    """A vector v (floats, exact) with vᵀSv certainly < 0 for every matrix in S (a proof
    that no matrix in S is positive semidefinite), or None. v = eigenvector of the
    smallest eigenvalue of the midpoint.

    Parameters
    ----------
    S : arb_mat
        A square matrix enclosure (symmetrized first).

    Returns
    -------
    (ndarray, arb) or None
        The vector and the enclosure of vᵀSv.
    """
    S = sym(S)
    m = mid(S)
    w, U = np.linalg.eigh(0.5 * (m + m.T))
    v = U[:, 0]
    va = mat(v[:, None])
    q = (va.transpose() * S * va)[0, 0]
    if q < 0:
        return v, q
    return None


def quad_form(S: arb_mat, v: np.ndarray) -> arb:
    """An enclosure of vᵀSv for the float vector v taken exactly.

    Parameters
    ----------
    S : arb_mat
        A square matrix enclosure.
    v : ndarray
        (n,) floats.

    Returns
    -------
    arb
    """
    va = mat(np.asarray(v, dtype=float)[:, None])
    return (va.transpose() * S * va)[0, 0]


def pnorm_sq_bound(T: arb_mat, P: arb_mat, est: float | None = None) -> arb | None:
    """A number c (exact arb) with ‖T‖_P² < c proven, i.e. cP − TᵀPT ≻ 0 (P-induced norm,
    ‖x‖_P² = xᵀPx). ``est``: a float estimate of ‖T‖_P² (computed from midpoints if None).
    None if not proven.

    Parameters
    ----------
    T : arb_mat
        The matrix enclosure whose P-norm is bounded.
    P : arb_mat
        The symmetric positive definite weight.
    est : float, optional
        A float estimate of ‖T‖_P²; the proven bound is tried at est·(1 + slack) for the
        slacks of :data:`SLACK_LADDER`.

    Returns
    -------
    arb or None
    """
    if est is None:
        Pm, Tm = mid(P), mid(T)
        w, U = np.linalg.eigh(0.5 * (Pm + Pm.T))
        Ph = (U * np.sqrt(w)) @ U.T
        Pmh = (U / np.sqrt(w)) @ U.T
        est = float(np.linalg.norm(Ph @ Tm @ Pmh, 2) ** 2)
    for slack in SLACK_LADDER:
        c = arb(est * (1 + slack) + _C.SCALE_FLOOR)
        if is_pd(P * c - T.transpose() * P * T):
            return c
    return None


def entry_bound_from_pnorm(c: arb, P: arb_mat, Pinv: arb_mat) -> arb_mat:
    """The matrix of balls [−b_ij, b_ij] with b_ij = c·sqrt(Pinv_ii·P_jj): contains every
    matrix Z with ‖Z‖_P ≤ c (|e_iᵀZe_j| ≤ ‖e_i‖_{P,dual}·‖Z‖_P·‖e_j‖_P).

    Parameters
    ----------
    c : arb
        A bound of ‖Z‖_P.
    P, Pinv : arb_mat
        The weight and an enclosure of its inverse.

    Returns
    -------
    arb_mat
    """
    n = P.nrows()
    out = arb_mat(n, n)
    for i in range(n):
        for j in range(n):
            b = c * (Pinv[i, i] * P[j, j]).sqrt()
            out[i, j] = arb(0, upper(b))
    return out


def ball_hull_zero(M: arb_mat) -> arb_mat:
    """Entrywise hull of M and 0.

    Parameters
    ----------
    M : arb_mat
        A matrix of balls.

    Returns
    -------
    arb_mat
    """
    out = arb_mat(M.nrows(), M.ncols())
    for i in range(M.nrows()):
        for j in range(M.ncols()):
            out[i, j] = M[i, j].union(arb(0))
    return out


# ------------------------------------------------------------------ exact rationals


def q(x: float) -> fmpq:
    """The exact rational value of a double.

    Parameters
    ----------
    x : float
        A finite double.

    Returns
    -------
    fmpq
    """
    from fractions import Fraction

    f = Fraction(float(x))
    return fmpq(f.numerator, f.denominator)


def qmat(a) -> fmpq_mat:
    """The exact rational matrix of a float array (:func:`q` entrywise).

    Parameters
    ----------
    a : array_like
        A float scalar, vector (one row) or matrix.

    Returns
    -------
    fmpq_mat
    """
    a = np.atleast_2d(np.asarray(a, dtype=float))
    r, c = a.shape
    return fmpq_mat(r, c, [q(v) for v in a.reshape(-1)])


def q_to_arb(x: fmpq) -> arb:
    """A ball containing the rational x (exact when x is a double).

    Parameters
    ----------
    x : fmpq
        A rational.

    Returns
    -------
    arb
    """
    fx = float(x.p) / float(x.q) if x.q != 0 else math.nan
    if math.isfinite(fx) and q(fx) == x:
        return arb(fx)
    return arb(x)


def qmat_to_arb(M: fmpq_mat) -> arb_mat:
    """A ball matrix containing the rational matrix M (:func:`q_to_arb` entrywise).

    Parameters
    ----------
    M : fmpq_mat
        A rational matrix.

    Returns
    -------
    arb_mat
    """
    return arb_mat([[q_to_arb(M[i, j]) for j in range(M.ncols())] for i in range(M.nrows())])


def q_is_zero(M: fmpq_mat) -> bool:
    """Whether every entry of the rational matrix M is exactly 0.

    Parameters
    ----------
    M : fmpq_mat
        A rational matrix.

    Returns
    -------
    bool
    """
    return all(M[i, j] == 0 for i in range(M.nrows()) for j in range(M.ncols()))


def exact_G0(A, B) -> fmpq_mat | None:
    """The exact rational solution G0 of A G0 − G0 A = A, G0 B = 0 (the design equations
    of Theorem 3 with Y0 = 0, Assumption 1) for the doubles A, B taken as exact, or None
    if it has no unique solution. Normal equations in exact arithmetic, then the residual
    is checked to be exactly 0.

    Parameters
    ----------
    A : array_like
        (n, n) state matrix (doubles, taken as exact rationals).
    B : array_like
        (n, m) input matrix (doubles, taken as exact rationals).

    Returns
    -------
    fmpq_mat or None
    """
    Aq, Bq = qmat(A), qmat(B)
    n = Aq.nrows()
    m = Bq.ncols()
    # unknown g = vec(G0) (row-major: G0[i, k] -> i*n + k)
    rows, rhs = [], []
    for i in range(n):
        for j in range(n):
            r = [fmpq(0)] * (n * n)
            for k in range(n):
                r[i * n + k] += Aq[k, j] * (-1)  # −(G0 A)_ij = −Σ_k G0_ik A_kj
                r[k * n + j] += Aq[i, k]  # (A G0)_ij = Σ_k A_ik G0_kj
            rows.append(r)
            rhs.append(Aq[i, j])
    for i in range(n):
        for j in range(m):
            r = [fmpq(0)] * (n * n)
            for k in range(n):
                r[i * n + k] += Bq[k, j]
            rows.append(r)
            rhs.append(fmpq(0))
    Mq = fmpq_mat(len(rows), n * n, [v for r in rows for v in r])
    bq = fmpq_mat(len(rhs), 1, rhs)
    Mt = Mq.transpose()
    N = Mt * Mq
    if N.rank() < n * n:
        return None
    g = N.solve(Mt * bq)
    if not q_is_zero(Mq * g - bq):
        return None
    return fmpq_mat(n, n, [g[i, 0] for i in range(n * n)])
