"""Homogeneous controller design, Theorem 3 (equations (8), (9), (10), (12)).

Steps (docs/theory.md, section 3):

1. solve the linear equations A G0 − G0 A + B Y0 = A, G0 B = 0 (equation (8));
2. G_d = I + μ G0, A0 = A + B Y0 (G0 − I)⁻¹, K0 = Y0 (G0 − I)⁻¹; check equation (9);
3. solve the LMI, equation (10), for (X, Y) as an SDP (cvxpy + Clarabel), or take the
   user's X, Y;
4. P = X⁻¹, K = Y X⁻¹ (equation (12)).

LMI objectives (``objective=``), all followed by the normalization (``normalization=``):

- ``"max_margin"`` (default): maximize t subject to X ⪰ tI, G_dX + XG_dᵀ ⪰ tI,
  trace X = n — the most interior solution; well conditioned.
- ``"min_cond"``: minimize κ subject to I ⪯ X ⪯ κI, G_dX + XG_dᵀ ⪰ εI —
  makes ‖·‖ as close to Euclidean as the equality allows.
- ``"feasibility"``: a solution with X ⪰ I, G_dX + XG_dᵀ ⪰ I (the one of least
  trace X: the solution set is a cone, unbounded without it).

The SDP is solved in balanced coordinates x = diag(t) x̂ (t = √diag X of the block
design of :mod:`homdisc_cli.synthesis.design_block`, B̂ with unit columns): cond X grows ~10× per
state of a chain, cond X̂ stays ~1e2, so Clarabel sees a well-scaled problem; the
objectives apply to X̂.

The LMI is homogeneous in (X, Y); ``normalization="x11"`` (default, as the
paper's printed solutions) scales the solution so that X11 = 1, ``"trace"``
so that trace X = n, ``"none"`` keeps the solver's scale.

User-given X, Y (the paper's printed values) are rounded; with ``polish=True``
(default) they are projected onto the subspace where the equality of equation (10) holds
exactly (the smallest change in Frobenius norm), so that the closed-form flow of
Corollary 1 is the true closed loop. Both residuals are reported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core import constants as _C
from ..core.dilation import Dilation
from ..core.homogeneity import mu_violation, rho_violation
from ..core.linalg import ctrb_index, is_nilpotent, nilpotency_residual, state_space, sym
from ..core.text import one_line
from ..errors import DesignError
from ..registry import DEFAULT_DESIGN_METHOD as DEFAULT_METHOD
from ..registry import (
    DEFAULT_NORMALIZATION,
    DEFAULT_OBJECTIVE,
    NORMALIZATIONS,
    OBJECTIVES,
    check_name,
)
from ..registry import DESIGN_METHODS as METHODS

#: γ of the block designs whose √diag X balance the SDP (tried in turn if the solver fails)
BALANCING_GAMMAS = (1.0, 0.3, 3.0, 0.1, 0.6, 10.0)
# given X, Y off the eq:LMI equality by more than this are rejected, not polished
GIVEN_RESIDUAL_MAX = 1e-3
#: relative residual above which the linear equations (8) or the identity (9) count as
#: unsolved, and an SDP solution of (10) in balanced coordinates as inaccurate
EQUATION_RTOL = 1e-8
#: entries of G0, Y0 below this (relative to max|G0|) are least-squares round-off: exact zeros
CHOP_RTOL = 1e-12
#: the relative residual of (10) above which the final X, Y are refused
RESIDUAL_MAX = 1e-3
#: K0 below this relative to K is zero (the plant is nilpotent: no pre-feedback)
K0_ZERO_RTOL = 1e-13
#: margin of the SDP's strict inequality G_dX + XG_dᵀ ⪰ eps·I (X₁₁-normalized scale)
LMI_EPS = 1e-6


@dataclass
class Design:
    """Result of Theorem 3 for one single- or multi-input pair (A, B)."""

    A: np.ndarray
    B: np.ndarray
    mu: float
    rho: float
    n: int
    m: int
    n_tilde: int
    G0: np.ndarray
    Y0: np.ndarray
    Gd: np.ndarray
    A0: np.ndarray
    K0: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    P: np.ndarray
    K: np.ndarray
    alpha: float
    beta: float
    lmi_residual: float
    identity_residual: float
    x_min_eig: float
    gdx_min_eig: float
    nilpotent: bool
    nilpotency_residual: float
    assumption1: bool
    source: str
    objective: str | None
    normalization: str
    lmi_residual_given: float | None = None
    dil: Dilation = field(repr=False, default=None)

    @property
    def Atilde(self) -> np.ndarray:
        """Ã = A + B(K0 + K) + ρ G_d (equation (16))."""
        return self.A + self.B @ (self.K0 + self.K) + self.rho * self.Gd

    @property
    def hhat(self) -> float:
        """ĥ = 1/(|μ|ρn), the base sampling step of the consistency analysis (inf for μ = 0)."""
        return 1.0 / (abs(self.mu) * self.rho * self.n) if self.mu != 0 else float("inf")

    @property
    def K0_zero(self) -> bool:
        """K0 = 0 up to rounding (max|K0| ≤ 1e-13·(1 + max|K|)), as under Assumption 1: the
        one test used wherever the closed loop is written without the linear part."""
        return float(np.abs(self.K0).max()) <= K0_ZERO_RTOL * (1.0 + float(np.abs(self.K).max()))

    @property
    def coordinates_condition(self) -> float | None:
        """Skeel condition ‖|V⁻¹||V|‖_∞ of the eigenvectors V of G_d: 1 in chain coordinates
        (G_d diagonal). The dilation d(s) = V e^{Λs} V⁻¹ is evaluated in these coordinates,
        so the rounding of the state enters multiplied by it (a property of the plant's
        coordinates: after a change of coordinates T it is about cond T). None without a
        real eigendecomposition."""
        dil = self.dil
        if not (dil.eigen_ok and dil.real):
            return None
        if dil.diagonal:
            return 1.0
        V = np.asarray(dil.V, dtype=float)
        return float(np.max(np.abs(np.linalg.inv(V)) @ np.abs(V) @ np.ones(self.n)))

    def conditioned_hnorm_range(self, digits: float = 8.0) -> list[float] | None:
        """[lo, hi]: the ‖x‖_d range where homdisc's evaluation of ũ_h (and u), made in the
        eigen-coordinates of G_d, keeps at least ``digits`` digits beyond the map's own
        conditioning: eps·cond·e^{(λmax−λmin)|ln r|}
        ≤ 10^−digits for a non-normal G_d (components along fast eigen-directions are then
        below the rounding of the slow ones). None = every scale (G_d diagonal: chain
        coordinates).

        Parameters
        ----------
        digits : float, optional
            Decimal digits of accuracy asked of u(x) (the condition number allowed is 10^(16
            − digits)).
        """
        c = self.coordinates_condition
        if c is None or self.dil.diagonal:
            return None
        lam = np.real(np.asarray(self.dil.lam))
        spread = float(lam.max() - lam.min())
        budget = math.log(10.0 ** (-digits) / (np.finfo(float).eps * c))
        if budget <= 0:
            return [1.0, 1.0]
        if spread <= 0:
            return None
        smax = budget / spread
        return [math.exp(-smax), math.exp(smax)]

    def to_dict(self) -> dict:
        """JSON-ready dict with the keys of gains.json (docs/outputs.md) and diagnostics."""
        out = {
            "mu": self.mu,
            "rho": self.rho,
            "n_tilde": self.n_tilde,
            "G0": self.G0,
            "Gd": self.Gd,
            "K0": self.K0,
            "K": self.K,
            "P": self.P,
            "X": self.X,
            "Y": self.Y,
            "alpha": self.alpha,
            "beta": self.beta,
            "lmi_residual": self.lmi_residual,
            "lmi_residual_given": self.lmi_residual_given,
            "identity_residual": self.identity_residual,
            "x_min_eig": self.x_min_eig,
            "gdx_min_eig": self.gdx_min_eig,
            "nilpotent": self.nilpotent,
            "assumption1": self.assumption1,
            "source": self.source,
            "objective": self.objective,
            "normalization": self.normalization,
            "cond_X": float(np.linalg.cond(self.X)),
            # the matrix the homogeneous norm works with (balanced for long chains)
            "cond_norm": getattr(self.dil, "cond_norm", None),
            # how well the float state determines the control (docs/theory.md, section 14)
            "cond_coordinates": self.coordinates_condition,
            "hnorm_conditioned_range": self.conditioned_hnorm_range(),
        }
        return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in out.items()}


def solve_G0_Y0(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Solve equation (8): A G0 − G0 A + B Y0 = A, G0 B = 0 (least squares, min-norm).

    Returns (G0, Y0, residual). Under Assumption 1 the solution is unique with Y0 = 0.
    Solved for A divided by its largest entry c (G0 is the same, Y0 scales with c), so
    huge or tiny entries of A neither overflow nor lose the equation in round-off.

    Parameters
    ----------
    A : ndarray
        (n, n) plant matrix.
    B : ndarray
        (n, 1) input matrix.
    """
    A = np.asarray(A, dtype=float)
    c = float(np.max(np.abs(A))) if A.size else 0.0
    if c > 0 and np.isfinite(c) and c != 1.0:
        G0, Y0, res = solve_G0_Y0(A / c, B)
        return G0, Y0 * c, res
    n, m = B.shape
    I_n = np.eye(n)
    # column-major vec: vec(AG) = (I⊗A)vec G, vec(GA) = (Aᵀ⊗I)vec G, vec(BY) = (I⊗B)vec Y
    top = np.hstack([np.kron(I_n, A) - np.kron(A.T, I_n), np.kron(I_n, B)])
    bot = np.hstack([np.kron(B.T, I_n), np.zeros((n * m, m * n))])
    M = np.vstack([top, bot])
    rhs = np.concatenate([A.reshape(-1, order="F"), np.zeros(n * m)])
    sol, *_ = np.linalg.lstsq(M, rhs, rcond=None)
    G0 = sol[: n * n].reshape((n, n), order="F")
    Y0 = sol[n * n :].reshape((m, n), order="F")
    res = np.linalg.norm(A @ G0 - G0 @ A + B @ Y0 - A) + np.linalg.norm(G0 @ B)
    return G0, Y0, float(res / max(1.0, np.linalg.norm(A)))


def _snap_integer_G0(A, B, G0, Y0):
    """G0 rounded to integers when that solves equation (8) exactly in floating point.

    In chain coordinates (and after integer unimodular changes of them) the exact solution
    of equation (8) is an integer matrix; the least-squares solve returns it with an error
    of a few ulps, which the dilation d(s) = e^{sG_d} amplifies by |s| (‖x‖_d = e^s, up to
    ~700): a relative error of ~1e-13 in the consistent control at large or tiny states.
    Kept only when the residual of (8) is then exactly zero (no structure is invented)."""
    if np.any(Y0):
        return G0
    R = np.round(G0)
    if float(np.max(np.abs(G0 - R))) > _C.REL_SLACK * max(1.0, float(np.max(np.abs(G0)))):
        return G0
    if np.any(A @ R - R @ A - A) or np.any(R @ B):
        return G0
    return R


def lmi_residual(A0, B, Gd, rho, X, Y) -> float:
    """Relative residual of the equality in equation (10) (X, Y scaled by their largest entry
    first: the equality is homogeneous in (X, Y), so huge or tiny entries do not
    overflow). NaN when it cannot be computed; callers treat that as a failure.

    Parameters
    ----------
    A0 : ndarray
        (n, n) matrix A + B K0 (nilpotent).
    B : ndarray
        (n, 1) input matrix.
    Gd : ndarray
        (n, n) generator of the dilation.
    rho : float
        Convergence rate ρ > 0.
    X, Y : ndarray
        The candidate solution.
    """
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        s = max(float(np.max(np.abs(X))), float(np.max(np.abs(Y))) if Y.size else 0.0)
        if not (s > 0 and np.isfinite(s)):
            return float("nan")
        Xs, Ys = X / s, Y / s
        R = A0 @ Xs + Xs @ A0.T + B @ Ys + Ys.T @ B.T + rho * (Gd @ Xs + Xs @ Gd.T)
        return float(np.linalg.norm(R) / max(np.linalg.norm(Xs), _C.SCALE_FLOOR))


def _lmi_operator(A0, B, Gd, rho):
    """Matrix of the linear map (vec X, vec Y) -> vec of the equality of equation (10)
    (X symmetric)."""
    n, m = B.shape
    # parametrize symmetric X by its upper triangle
    iu = np.triu_indices(n)
    cols = []
    for i, j in zip(*iu, strict=True):
        E = np.zeros((n, n))
        E[i, j] = E[j, i] = 1.0
        R = A0 @ E + E @ A0.T + rho * (Gd @ E + E @ Gd.T)
        cols.append(R[iu])
    for i in range(m):
        for j in range(n):
            E = np.zeros((m, n))
            E[i, j] = 1.0
            R = B @ E + E.T @ B.T
            cols.append(R[iu])
    return np.array(cols).T, iu


def polish_XY(A0, B, Gd, rho, X, Y):
    """Smallest (Frobenius) change of (X, Y) that makes the equality of equation (10) exact.

    Parameters
    ----------
    A0 : ndarray
        (n, n) matrix A + B K0 (nilpotent).
    B : ndarray
        (n, 1) input matrix.
    Gd : ndarray
        (n, n) generator of the dilation.
    rho : float
        Convergence rate ρ > 0.
    X, Y : ndarray
        A solution of the LMI (10) to project onto its exact equality.
    """
    n, m = B.shape
    L, iu = _lmi_operator(A0, B, Gd, rho)
    w = np.concatenate([X[iu], Y.reshape(-1)])
    # project w onto null(L): w - L⁺ L w
    corr = np.linalg.lstsq(L, L @ w, rcond=None)[0]
    w2 = w - corr
    X2 = np.zeros((n, n))
    X2[iu] = w2[: len(iu[0])]
    X2 = X2 + np.triu(X2, 1).T
    Y2 = w2[len(iu[0]) :].reshape(m, n)
    return X2, Y2


def balancing(A0, B, Gd, mu: float, rho: float, gamma: float = 1.0) -> np.ndarray:
    """Diagonal state scaling t (X = diag(t) X̂ diag(t)) under which the LMI (10) is well
    conditioned: t = √diag X of the closed-form block design (single input), which makes
    X̂ unit-diagonal with a condition number ~1e2 for chains up to n = 12 while cond X
    grows ~10× per state. Ones for multi-input pairs or when the block design fails."""
    n, m = B.shape
    if m != 1:
        return np.ones(n)
    from .design_block import block_XY

    try:
        Xb, _ = block_XY(A0, B, Gd, mu, rho, gamma)
    except (DesignError, np.linalg.LinAlgError):
        return np.ones(n)
    d = np.diag(Xb)
    if not np.all(d > 0) or not np.all(np.isfinite(d)):
        return np.ones(n)
    t = np.sqrt(d / d[0])
    return t


def solve_lmi(A0, B, Gd, rho, objective: str = DEFAULT_OBJECTIVE, eps: float = LMI_EPS,
              scale=None):
    """Solve equation (10) as an SDP with cvxpy/Clarabel. Returns (X, Y) before normalization.

    ``scale`` (vector t > 0): solve in the balanced coordinates x = diag(t) x̂, i.e. for
    X̂ = T⁻¹XT⁻¹, Ŷ = YT⁻¹ with T⁻¹A0T, T⁻¹B, T⁻¹G_dT (the same LMI); the objectives
    then apply to X̂.

    Parameters
    ----------
    A0 : ndarray
        (n, n) matrix A + B K0 (nilpotent).
    B : ndarray
        (n, 1) input matrix.
    Gd : ndarray
        (n, n) generator of the dilation.
    rho : float
        Convergence rate ρ > 0.
    objective : str, optional
        SDP objective (registry ``OBJECTIVES``).
    eps : float, optional
        Margin of the strict inequality G_dX + XG_dᵀ ⪰ eps·I (objective dependent).
    scale : ndarray, optional
        Vector t > 0 of the balanced coordinates x = diag(t) x̂ (None: the given coordinates).
    """
    check_name(objective, OBJECTIVES, "objective", field="design.objective", error=DesignError)
    if scale is not None:
        t = np.asarray(scale, dtype=float)
        Ti = 1.0 / t
        Bs = Ti[:, None] * B
        bn = np.linalg.norm(Bs, axis=0)  # B̂ with unit columns: Ŷ of order one too
        bn = np.where(bn > 0, bn, 1.0)
        Xs, Ys = solve_lmi(Ti[:, None] * A0 * t[None, :], Bs / bn[None, :],
                           Ti[:, None] * Gd * t[None, :], rho, objective, eps)
        return t[:, None] * Xs * t[None, :], (Ys / bn[:, None]) * t[None, :]
    import cvxpy as cp

    n, m = B.shape
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((m, n))
    eq = A0 @ X + X @ A0.T + B @ Y + Y.T @ B.T + rho * (Gd @ X + X @ Gd.T)
    GX = Gd @ X + X @ Gd.T
    GXs = 0.5 * (GX + GX.T)
    eye = np.eye(n)
    cons = [0.5 * (eq + eq.T) == 0]
    if objective == "max_margin":
        t = cp.Variable()
        cons += [X >> t * eye, GXs >> t * eye, cp.trace(X) == n]
        prob = cp.Problem(cp.Maximize(t), cons)
    elif objective == "min_cond":
        k = cp.Variable()
        cons += [X >> eye, X << k * eye, GXs >> eps * eye]
        prob = cp.Problem(cp.Minimize(k), cons)
    else:  # "feasibility"
        cons += [X >> eye, GXs >> eye]
        # the smallest such X (a bounded problem: the solution set is a cone, and an
        # interior-point solver fails on the unbounded one for long chains)
        prob = cp.Problem(cp.Minimize(cp.trace(X)), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except (cp.error.SolverError, ValueError, ArithmeticError) as exc:
        raise DesignError(_numerical(f"Clarabel stopped ({one_line(exc)})", A0, rho, "sdp")
                          ) from None
    if prob.status not in ("optimal", "optimal_inaccurate") or X.value is None:
        if prob.status in ("infeasible", "infeasible_inaccurate"):
            raise DesignError(f"design: equation (10) has no solution: the solver reports the "
                              f"LMI infeasible (status {prob.status})")
        raise DesignError(_numerical(f"no solution found (solver status {prob.status})", A0,
                                     rho, "sdp"))
    return sym(np.asarray(X.value)), np.asarray(Y.value).reshape(m, n)


def _accurate(A0, B, Gd, rho, X, Y) -> bool:
    """X, Y solve the equality of (10) to 1e-8 and X, G_dX + XG_dᵀ are positive definite
    (tested on the unit-diagonal scalings)."""
    d = np.diag(X)
    if not np.all(d > 0) or lmi_residual(A0, B, Gd, rho, X, Y) > EQUATION_RTOL:
        return False
    s = np.sqrt(d)
    S = np.outer(s, s)
    return bool(np.linalg.eigvalsh(X / S)[0] > 0
                and np.linalg.eigvalsh(sym(Gd @ X + X @ Gd.T) / S)[0] > 0)


def _solve_lmi_balanced(A0, B, Gd, mu, rho, objective):
    """The SDP in the original coordinates when that is accurate (short chains: the
    results of earlier versions are kept), else in balanced coordinates
    (:func:`balancing`, one γ after another of BALANCING_GAMMAS until the solver
    succeeds)."""
    check_name(objective, OBJECTIVES, "objective", field="design.objective", error=DesignError)
    err = None
    try:
        X, Y = solve_lmi(A0, B, Gd, rho, objective)
        if _accurate(A0, B, Gd, rho, X, Y):
            return X, Y
    except DesignError as exc:
        err = exc
    for g_bal in BALANCING_GAMMAS:
        try:
            X, Y = solve_lmi(A0, B, Gd, rho, objective,
                             scale=balancing(A0, B, Gd, mu, rho, g_bal))
            if _accurate(A0, B, Gd, rho, X, Y):
                return X, Y
        except DesignError as exc:
            err = exc
    raise err or DesignError(_numerical("the solver's solution of (10) is not accurate "
                                        "(residual > 1e-8) in any balancing", A0, rho, "sdp"))


def _numerical(what: str, A, rho: float, source: str) -> str:
    """A numerical failure of the design, said as such, with what to try. ``A`` is the
    matrix the solver saw (after the balancing of the state), not the spec's A."""
    nz = np.abs(np.asarray(A, dtype=float))
    nz = nz[nz > 0]
    n = int(np.asarray(A).shape[0])
    spread = (f"; the balanced matrix the solver sees has entries from {float(nz.min()):.3g}"
              f" to {float(nz.max()):.3g}" if nz.size else "")
    if source != "sdp":
        return f"design: {what}"
    return (f"design: numerical failure of the LMI solver: {what} (this is not a property of "
            f"the plant: the LMI (10) with n = {n} states is too ill-conditioned for the "
            f"solver in double precision{spread}, rho = {rho:.3g}); try design.method block, "
            "another design.objective (min_cond), rescaling the state or time so that A's "
            "entries and rho are near 1, or giving design.X, design.Y")


def _dilation_step(A, B, mu, n):
    """Equations (8), (9): G0, Y0, G_d = I + μG0, A0 = A + BK0, K0 and the identity's residual."""
    # (8) is solved for B / c (c = its largest entry) and Y0 scaled back: the equations
    # are invariant under B -> B / c, Y0 -> c Y0, and their tolerances are absolute
    c_B = float(np.abs(B).max()) or 1.0
    Bs = B / c_B if c_B != 1.0 else B
    G0, Y0, res0 = solve_G0_Y0(A, Bs)
    if res0 > EQUATION_RTOL:
        raise DesignError(f"the linear equations (8) have no solution (residual {res0:.3g})")
    # least-squares round-off (~1e-16) is not structure: under Assumption 1, Y0 = 0 and G0
    # has integer eigenvalues (Remark rem:Gd_diag); report exact zeros
    chop = CHOP_RTOL * max(1.0, float(np.abs(G0).max()))
    G0 = np.where(np.abs(G0) < chop, 0.0, G0)
    Y0 = np.where(np.abs(Y0) < chop, 0.0, Y0)
    if c_B != 1.0:
        Y0 = Y0 / c_B
    G0 = _snap_integer_G0(A, B, G0, Y0)
    eye = np.eye(n)
    G0mI = G0 - eye
    if np.linalg.cond(G0mI) > _C.COND_MAX:
        raise DesignError("A, B: G0 - I of the linear equations (8) is singular (condition "
                          f"number > {_C.COND_MAX:.0e}): no dilation G_d = I + mu G0 for this pair")
    G0mI_inv = np.linalg.inv(G0mI)
    Gd = eye + mu * G0
    if np.max(np.linalg.eigvals(-Gd).real) >= 0:
        raise DesignError("G_d = I + mu G0 is not anti-Hurwitz")
    A0 = A + B @ Y0 @ G0mI_inv
    K0 = Y0 @ G0mI_inv
    id_res = np.linalg.norm(A0 @ Gd - (Gd + mu * eye) @ A0) + np.linalg.norm(Gd @ Bs - Bs)
    id_res = float(id_res / max(1.0, np.linalg.norm(A0)))
    if id_res > EQUATION_RTOL:
        raise DesignError(f"the identity of equation (9) fails (residual {id_res:.3g})")

    return G0, Y0, Gd, A0, K0, id_res


def _xy_step(A0, B, Gd, mu, rho, n, m, X, Y, polish, method, gamma, objective):
    """X, Y of the LMI (10): given (checked, polished), the block construction or the SDP;
    returns (X, Y, source, objective, residual of the given X, Y or None)."""
    given = X is not None or Y is not None
    res_given = None
    if given:
        if X is None or Y is None:
            raise DesignError("design: give both X and Y, or neither")
        X = np.asarray(X, dtype=float)
        Y = np.asarray(Y, dtype=float).reshape(m, n)
        if X.shape != (n, n):
            raise DesignError(f"design.X: expected shape ({n}, {n}), got {X.shape}")
        if not np.allclose(X, X.T, rtol=_C.SYM_RTOL, atol=_C.ROUNDOFF_RTOL * np.abs(X).max()):
            raise DesignError("design.X: must be symmetric")
        X = sym(X)
        res_given = lmi_residual(A0, B, Gd, rho, X, Y)
        if not np.isfinite(res_given):
            raise DesignError("design.X, design.Y: the residual of equation (10) cannot be "
                              "computed (entries too large or not finite)")
        if not res_given <= GIVEN_RESIDUAL_MAX:
            raise DesignError(
                f"design.X, design.Y: do not satisfy equation (10) (relative residual "
                f"{res_given:.3g} > "
                f"{GIVEN_RESIDUAL_MAX:g}; rounding alone gives ~1e-5)"
            )
        if polish:
            X, Y = polish_XY(A0, B, Gd, rho, X, Y)
        source, objective = "given", None
    elif method == "block":
        from .design_block import DEFAULT_GAMMA, block_XY

        X, Y = block_XY(A0, B, Gd, mu, rho, DEFAULT_GAMMA if gamma is None else gamma)
        source, objective = "block", None
    else:
        objective = objective or DEFAULT_OBJECTIVE
        X, Y = _solve_lmi_balanced(A0, B, Gd, mu, rho, objective)
        source = "sdp"

    return X, Y, source, objective, res_given


def _normalized_definite(X, Y, Gd, A, rho, n, normalization, source):
    """X, Y scaled by the normalization, checked positive definite (with G_dX + XG_dᵀ) in
    their unit-diagonal scaling; returns (X, Y, X̂, √diag X, λ_min X, λ_min(G_dX + XG_dᵀ))."""
    scale = {"x11": 1.0 / X[0, 0] if X[0, 0] > 0 else 1.0, "trace": n / np.trace(X), "none": 1.0}[
        normalization
    ]
    if normalization != "none" and scale > 0:
        X, Y = X * scale, Y * scale
    # definiteness and P = X⁻¹ in the balanced coordinates X = S X̂ S, S = diag(√X_ii):
    # exact signs and an accurate inverse even when cond X is far beyond 1/eps
    dX = np.diag(X)
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
        raise DesignError(_numerical("X, Y are not finite", A, rho, source))
    if not np.all(dX > 0):
        if source == "sdp":
            raise DesignError(_numerical("the solver's X is not positive definite (a "
                                         "diagonal entry is <= 0)", A, rho, source))
        raise DesignError("design.X: not positive definite (a diagonal entry is <= 0)")
    sX = np.sqrt(dX)
    Xh = X / np.outer(sX, sX)
    GX = sym(Gd @ X + X @ Gd.T)
    x_min_h = float(np.linalg.eigvalsh(Xh)[0])
    g_min_h = float(np.linalg.eigvalsh(GX / np.outer(sX, sX))[0])
    if x_min_h <= 0:
        if source == "sdp":
            raise DesignError(_numerical("the solver's X is not positive definite (smallest "
                                         f"eigenvalue of its unit-diagonal scaling "
                                         f"{x_min_h:.3g})", A, rho, source))
        raise DesignError("design.X: not positive definite (smallest eigenvalue of the "
                          f"unit-diagonal scaling {x_min_h:.3g})")
    if g_min_h <= 0:
        msg = ("G_d X + X G_dᵀ is not positive definite (smallest eigenvalue of its "
               f"scaling {g_min_h:.3g})")
        if source == "sdp":
            raise DesignError(_numerical("the solver's " + msg, A, rho, source))
        raise DesignError(f"design: {msg}")
    x_min = float(np.linalg.eigvalsh(X)[0])
    gdx_min = float(np.linalg.eigvalsh(GX)[0])
    # below rounding, report the lower bound λ_min(S X̂ S) ≥ λ_min(X̂) min S²
    if x_min <= 0:
        x_min = x_min_h * float(dX.min())
    if gdx_min <= 0:
        gdx_min = g_min_h * float(dX.min())
    return X, Y, Xh, sX, x_min, gdx_min


def design_controller(
    A,
    B=None,
    mu: float | None = None,
    rho: float | None = None,
    X=None,
    Y=None,
    normalization: str = DEFAULT_NORMALIZATION,
    objective: str | None = None,
    polish: bool = True,
    nilpotent_tol: float = _C.NILPOTENT_TOL,
    method: str = DEFAULT_METHOD,
    gamma=None,
) -> Design:
    """Design the homogeneous controller of equation (11) (Theorem 3).

    ``X``, ``Y`` given: no SDP is solved (the residual of equation (10) is still checked, and the
    values are polished onto the exact equality unless ``polish=False``).
    ``method="block"``: X, Y from the closed-form block construction
    (:func:`homdisc_cli.synthesis.design_block.block_XY`, single input; ``gamma`` scalar or n − 1
    positive numbers selects the member of the solution family) instead of the SDP.
    ``A`` may be a state-space object (anything with ``.A`` and ``.B``, e.g. a
    python-control ``StateSpace``) with ``B`` omitted: ``design_controller(sys, mu=-0.25,
    rho=1.0)``. Raises :class:`DesignError` with a reason when a step fails.

    Parameters
    ----------
    A : array_like or state-space object
        (n, n) plant matrix, or an object with ``.A`` and ``.B`` (B then omitted).
    B : array_like, optional
        (n, m) input matrix (m = 1 here; multi-input plants:
        :func:`homdisc_cli.design_blocks`).
    mu : float
        Homogeneity degree μ ∈ [−1, 1/ñ], μ ≠ 0 (μ < 0 finite time, μ > 0 fixed time with a
        second design).
    rho : float
        Convergence rate ρ > 0 of d/dt‖x‖_d = −ρ‖x‖_d^{1+μ}.
    X, Y : array_like, optional
        A given solution of the LMI (10) (both or neither); no SDP is solved.
    normalization : str, optional
        Scaling of the SDP's solution (registry ``NORMALIZATIONS``; default ``x11``: X₁₁ =
        1).
    objective : str, optional
        SDP objective (registry ``OBJECTIVES``; default ``max_margin``).
    polish : bool, optional
        Project a given X, Y onto the exact equality of (10) (default True).
    nilpotent_tol : float, optional
        Relative tolerance of the nilpotency test of A (reported as ``nilpotent``).
    method : str, optional
        ``sdp`` (default) or ``block`` (closed-form X, Y, no solver).
    gamma : float or sequence of float, optional
        With ``method='block'``: the member of the solution family (scalar or n − 1 positive
        numbers).
    """
    if mu is None or rho is None:
        raise DesignError("mu, rho: both are required")
    if B is None:
        try:
            A, B = state_space(A)
        except TypeError as exc:
            raise DesignError(f"B: {exc}") from None
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    m = B.shape[1]
    mu, rho = float(mu), float(rho)
    check_name(normalization, NORMALIZATIONS, "normalization", field="design.normalization",
               error=DesignError)
    reason = rho_violation(rho)
    if reason:
        raise DesignError(f"rho: {reason}")
    check_name(method, METHODS, "design method", field="design.method", error=DesignError)
    n_tilde = ctrb_index(A, B)
    if n_tilde is None:
        raise DesignError("A, B: the pair is not controllable")
    reason = mu_violation(mu, n_tilde)
    if reason:
        raise DesignError(f"mu: {reason}")

    G0, Y0, Gd, A0, K0, id_res = _dilation_step(A, B, mu, n)
    X, Y, source, objective, res_given = _xy_step(A0, B, Gd, mu, rho, n, m, X, Y, polish,
                                                   method, gamma, objective)
    X, Y, Xh, sX, x_min, gdx_min = _normalized_definite(X, Y, Gd, A, rho, n,
                                                        normalization, source)
    res = lmi_residual(A0, B, Gd, rho, X, Y)
    if not res <= RESIDUAL_MAX:
        raise DesignError(_numerical(f"X, Y do not satisfy equation (10) (relative residual "
                                     f"{res:.3g})", A, rho, source))
    P = sym(np.linalg.inv(Xh) / np.outer(sX, sX))
    K = Y @ P
    dil = Dilation(Gd, P)
    nil_res = nilpotency_residual(A)
    nil = is_nilpotent(A, nilpotent_tol)
    return Design(
        A=A, B=B, mu=mu, rho=rho, n=n, m=m, n_tilde=n_tilde, G0=G0, Y0=Y0, Gd=Gd, A0=A0, K0=K0,
        X=X, Y=Y, P=P, K=K, alpha=dil.alpha, beta=dil.beta, lmi_residual=res,
        identity_residual=id_res, x_min_eig=x_min, gdx_min_eig=gdx_min, nilpotent=nil,
        nilpotency_residual=nil_res, assumption1=bool(nil and m == 1), source=source,
        objective=objective, normalization=normalization, lmi_residual_given=res_given, dil=dil,
    )


def remark_XY(mu: float, rho: float, x11: float = 1.0):
    """Closed-form X = x11 X̃, Y of Remark 3 for the double integrator (n = 2).

    Parameters
    ----------
    mu : float
        Homogeneity degree μ.
    rho : float
        Convergence rate ρ > 0.
    x11 : float, optional
        The free entry X₁₁ > 0 of Remark 3's closed form.
    """
    Xt = np.array(
        [[1.0, -rho * (1 - mu)], [-rho * (1 - mu), 7 * (2 - mu) ** 2 * rho**2 * (1 - mu) / 8]]
    )
    row = [(8 - 7 * (2 - mu)) / 8, -7 * rho * (2 - mu) / 8]
    Y = rho**2 * (2 - mu) * (1 - mu) * x11 * np.array([row])
    return x11 * Xt, Y


__all__ = [
    "Design",
    "design_controller",
    "solve_G0_Y0",
    "solve_lmi",
    "polish_XY",
    "lmi_residual",
    "remark_XY",
    "OBJECTIVES",
    "NORMALIZATIONS",
    "METHODS",
]
