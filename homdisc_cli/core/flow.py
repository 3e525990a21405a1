"""Closed-form flow of the continuous closed loop, Corollary 1 (equations (15), (16)).

x(t+τ) = Q_τ(‖x(t)‖_d) x(t) with, for r > 0 and 1 + μρτ r^μ > 0,

    Q_τ(r) = d(ln r) expm(−ρ G_d ŝ) expm(Ã ŝ) d(−ln r),  ŝ = ln(1 + μρτ r^μ)/(ρμ),

Ã = A + B(K0 + K) + ρ G_d, and Q_τ(r) = 0 otherwise (μ < 0: the origin is reached).

Since d(ln r) and expm(−ρG_dŝ) commute, Q_τ(r) = d(σ) expm(Ãŝ) d(−ln r) with
σ = ln r − ρŝ, which keeps every factor well scaled for huge or tiny r.
From the LMI (equation (10)), ÃX + XÃᵀ = 0, so S = X^{-1/2} Ã X^{1/2} is skew-symmetric and
expm(Ãφ) = X^{1/2} R(φ) X^{-1/2} with the rotation R(φ) = expm(Sφ) (equation (17), with its
misprint corrected). iS is Hermitian: its eigendecomposition
iS = U Ω Uᴴ is computed once and R(φ) = U e^{−iΩφ} Uᴴ for any batch of φ.
"""

from __future__ import annotations

import copy
import math
import threading

import numpy as np

from ..errors import DesignError
from . import constants as _C
from .constants import EXP_SUM_MAX
from .linalg import spd_sqrt

__all__ = [
    "QUAD_PREFER",
    "QUAD_DIRECT_SAFETY",
    "QUAD_TRUNC_MAX",
    "QUAD_DELTA_GRID",
    "QUAD_NODE_CHOICES",
    "QUAD_NODES_MAX",
    "QUAD_DELTA_SINGLE",
    "ROT_EXACT_TOL",
    "ROT_DEFECTIVE_TOL",
    "TAYLOR_PHI_MAX",
    "TAYLOR_TERMS",
    "QUAD_SINGLE_TRUNC",
    "OM_ZERO_TOL",
    "QUAD_CHUNK",
    "QUAD_TAN_MAX",
    "Flow",
    "expm1_complex",
    "ClosedLoopQuadrature",
]

#: the quadrature form is used at δ_eff where its error bound is below QUAD_PREFER times
#: the direct formula's (see :class:`ClosedLoopQuadrature`; 0 = never, inf = wherever its
#: truncation error is below QUAD_TRUNC_MAX)
QUAD_PREFER = 1.0
#: the direct formula's rounding bound is multiplied by this before the comparison: its
#: error also carries the sensitivity to ln‖x‖_d (the Newton solve's rounding enters
#: d(σ), ŝ and d(−s), amplified by the same cancellation), measured ~10× the bound
#: against the high-precision reference (tests/test_control_accuracy.py)
QUAD_DIRECT_SAFETY = 10.0
#: ... and only where its estimated truncation error is below this (relative)
QUAD_TRUNC_MAX = 1e-12
#: the δ_eff grid on which the switch and the node count are chosen (per design)
QUAD_DELTA_GRID = (1e-8, 0.9, 65)
#: node counts tried (the truncation error of q nodes is estimated against 2q)
QUAD_NODE_CHOICES = (6, 8, 12, 16, 24, 32)
#: most Gauss–Legendre nodes
QUAD_NODES_MAX = QUAD_NODE_CHOICES[-1]
#: single-precision evaluators (the C export) use the quadrature up to this δ_eff
QUAD_DELTA_SINGLE = 0.5
#: the rotation form of expm(Ãφ) (X-skew symmetrization) is used only when Ã is X-skew to
#: this relative residual; otherwise the eigendecomposition of Ã itself (the symmetrized
#: matrix differs from Ã by residual·‖Ã‖, an O(δ_eff) relative error of ũ_h)
ROT_EXACT_TOL = 64 * 2.0 ** -52
#: ... and, when Ã's eigenvectors are ill-conditioned (a defective Ã), up to this
ROT_DEFECTIVE_TOL = 1e-8
#: plants without the quadrature form (A not nilpotent): where |ŝ|·‖Ã‖_∞ is at most this,
#: e^{Ãŝ}y is summed as its Taylor series with Ã itself (TAYLOR_TERMS terms), which keeps the
#: structural zeros of Ã and so the relative precision of components that d(σ) later
#: scales up by e^{(λmax−λmin)|σ|}; the eigen-form of Ã mixes every component
TAYLOR_PHI_MAX = 0.125
#: terms of that series: 0.125^11/11! < eps/4
TAYLOR_TERMS = 10
#: truncation error asked of the single-precision exporter's quadrature rule
QUAD_SINGLE_TRUNC = 1e-8
#: a rotation frequency |ω| ≤ OM_ZERO_TOL·n·eps·max|ω| is the eigensolver's rounding of 0
OM_ZERO_TOL = 8.0
#: states per chunk of the batched quadrature (its scratch arrays hold q·QUAD_CHUNK numbers)
QUAD_CHUNK = 1024
#: the batched quadrature forms e^{ibŝ} − 1 from tan(bŝ/4) where every |bŝ/4| is below this
#: (away from the pole at π/2), else from sin and cos of bŝ/2
QUAD_TAN_MAX = 1.5

_SCRATCH = threading.local()


def _scratch(k: int, size: int) -> list[np.ndarray]:
    """k float arrays of at least ``size`` elements, kept per thread and reused: the batched
    quadrature's node × state temporaries then touch no fresh memory pages per call (their
    page faults cost as much as the arithmetic)."""
    bufs = getattr(_SCRATCH, "bufs", None)
    if bufs is None or len(bufs) < k or bufs[0].size < size:
        size = max(size, bufs[0].size if bufs else 0)
        bufs = _SCRATCH.bufs = [np.empty(size) for _ in range(max(k, len(bufs or ())))]
    return bufs[:k]


def expm1_complex(w: complex) -> complex:
    """e^w − 1 for one complex w in relative precision (plain floats): with w = a + ib,
    e^{ib} − 1 = 2i sin(b/2)e^{ib/2} and e^w − 1 = expm1(a)e^{ib} + (e^{ib} − 1), the
    formula of the quadrature's mode loop and of the exported C.

    Parameters
    ----------
    w : complex
        The exponent.

    Returns
    -------
    complex
    """
    a, hb = w.real, 0.5 * w.imag
    sn = math.sin(hb)
    er, ei = -2.0 * sn * sn, 2.0 * sn * math.cos(hb)  # e^{ib} − 1
    if a == 0.0:
        return complex(er, ei)
    ea = math.expm1(a)
    return complex(ea * (1.0 + er) + er, ea * ei + ei)


def _om_noise(om) -> float:
    """n·eps·max|ω|: the scale of the eigensolver's absolute error on the frequencies ω."""
    om = np.asarray(om)
    return om.size * float(np.finfo(float).eps) * (float(np.max(np.abs(om))) if om.size else 0.0)


class Flow:
    """Precomputed closed-form flow for a :class:`~homdisc_cli.synthesis.design.Design` (μ ≠ 0).

    Parameters
    ----------
    design : Design
        A design with μ ≠ 0.

    Raises
    ------
    ValueError
        For μ = 0.
    """

    def __init__(self, design):
        if design.mu == 0:
            raise DesignError("mu: the closed-form flow needs mu != 0")
        self.design = design
        self.mu, self.rho = design.mu, design.rho
        self.dil = design.dil
        At = design.Atilde
        self.Atilde = At
        Xh, Xmh = spd_sqrt(design.X)
        S = Xmh @ At @ Xh
        self.skew_residual = float(np.linalg.norm(S + S.T) / max(np.linalg.norm(S), _C.SCALE_FLOOR))
        rot = self.skew_residual <= ROT_EXACT_TOL
        if not rot:  # the eigendecomposition of Ã itself (distinct eigenvalues ±iω)
            w, V = np.linalg.eig(At)
            if not (np.all(np.isfinite(V)) and np.linalg.cond(V) < _C.COND_MAX):
                # defective: the rotation form after all
                rot = self.skew_residual < ROT_DEFECTIVE_TOL
        if rot:
            Sk = 0.5 * (S - S.T)
            om, U = np.linalg.eigh(1j * Sk)
            # a frequency within the eigensolver's own error of 0 is 0 (an odd n always
            # has one: the determinant of a skew matrix of odd size is 0); its mode then
            # contributes exactly nothing to the O(ŝ) part of the quadrature form
            om = np.where(np.abs(om) <= OM_ZERO_TOL * _om_noise(om), 0.0, om)
            self.om = om  # R(φ) = U diag(e^{-i om φ}) Uᴴ
            self.left = Xh @ U  # expm(Ãφ) = left diag(e^{-i om φ}) right
            self.right = U.conj().T @ Xmh
            self.exact_rotation = True
        else:  # X, Y satisfy equation (10) only to rounding: eigendecomposition of Ã
            self.om = 1j * w  # e^{wφ} = e^{-i(iw)φ}
            self.left, self.right = V, np.linalg.inv(V)
            self.exact_rotation = False
        self._log_tau1 = {}  # τ -> ln(|μ|ρτ), for shat1
        self.quad = ClosedLoopQuadrature.build(self)
        self._lam_max = float(np.max(np.abs(self.dil.lam)))
        # the Taylor form of e^{Ãŝ} (plants without the quadrature form): Ã in the plant's
        # coordinates and in the eigen-coordinates z of G_d, one limit of |ŝ| for both
        self.taylor_limit = 0.0
        self.Atilde_z = None
        if self.quad is None:
            dil = self.dil
            norm = float(np.max(np.sum(np.abs(At), axis=1)))
            if dil.eigen_ok and dil.real:
                self.Atilde_z = np.asarray(dil.Vinv @ At @ dil.V, dtype=float)
                norm = max(norm, float(np.max(np.sum(np.abs(self.Atilde_z), axis=1))))
            self.taylor_limit = TAYLOR_PHI_MAX / max(norm, _C.SCALE_FLOOR)

    # ----------------------------------------------------------------- pieces
    def shat_log(self, a):
        """ŝ from a = ln(|μ|ρτ r^μ) = ln δ_eff, and the mask where Q_τ(r) ≠ 0.

        ŝ = ln(1 + μρτ r^μ)/(ρμ) of Corollary 1, evaluated without overflow or
        cancellation (``logaddexp`` for μ > 0; for μ < 0 ln(1 − e^a) by ``log1p(−e^a)``
        below a = −ln 2 and ``log(−expm1(a))`` above, both ends in relative precision); 0
        where Q_τ(r) = 0
        (μ < 0 and δ_eff ≥ 1: the origin is reached) or r = 0.

        Parameters
        ----------
        a : array_like
            ln δ_eff = ln(|μ|ρτ r^μ).

        Returns
        -------
        shat : ndarray
            ŝ (0 where the flow has stopped).
        alive : ndarray
            Where Q_τ(r) ≠ 0.
        """
        mu, rho = self.mu, self.rho
        a = np.asarray(a, dtype=float)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            if mu > 0:
                alive = np.isfinite(a)
                lg = np.logaddexp(0.0, a)  # ln(1 + e^a)
            else:
                alive = (a < 0) & np.isfinite(a)
                am = np.minimum(a, -_C.SCALE_FLOOR)
                # ln(1 − e^a) in relative precision at both ends (log1mexp)
                lg = np.where(am < _C.LOG1MEXP_SWITCH, np.log1p(-np.exp(am)),
                              np.log(-np.expm1(am)))
        return np.where(alive, lg / (rho * mu), 0.0), alive

    def shat(self, tau, s):
        """ŝ(τ, r) with s = ln r, and a mask of where Q_τ(r) ≠ 0 (see :meth:`shat_log`).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : array_like
            ln r.

        Returns
        -------
        shat, alive : ndarray
            As :meth:`shat_log`.
        """
        s = np.asarray(s, dtype=float)
        c = abs(self.mu) * self.rho
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            la = (math.log(c * tau) if np.ndim(tau) == 0 and c * tau > 0
                  else np.log(c * np.asarray(tau, dtype=float)))
            return self.shat_log(self.mu * s + la)

    def shat1(self, tau: float, s: float) -> tuple[float, bool]:
        """Scalar :meth:`shat` (one τ, one s = ln r) in plain floats: (ŝ, alive), the same
        formula as :meth:`shat_log` for the single-state fast paths.

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : float
            ln r.

        Returns
        -------
        shat : float
        alive : bool
        """
        mu, rho = self.mu, self.rho
        if not math.isfinite(s):
            return 0.0, False
        la = self._log_tau1.get(tau)
        if la is None:
            la = math.log(abs(mu) * rho * tau)
            if len(self._log_tau1) < 64:  # the few windows of a simulation
                self._log_tau1[tau] = la
        a = mu * s + la  # ln(|μ|ρτ r^μ)
        if mu > 0:
            lg = a + math.log1p(math.exp(-a)) if a > 0 else math.log1p(math.exp(a))
            return lg / (rho * mu), True
        if a >= 0:
            return 0.0, False
        lg = math.log1p(-math.exp(a)) if a < _C.LOG1MEXP_SWITCH else math.log(-math.expm1(a))
        return lg / (rho * mu), True

    def expm_Atilde(self, phi):
        """expm(Ã φ) for scalar phi -> (n, n) or array phi -> (N, n, n).

        Parameters
        ----------
        phi : float or array_like
            Argument(s).

        Returns
        -------
        ndarray
        """
        phi = np.asarray(phi, dtype=float)
        # I + left diag(e^{−iωφ} − 1) right: the O(φ) part in relative precision (see
        # :meth:`rotate`)
        E1 = np.expm1(-1j * np.multiply.outer(phi.reshape(-1), self.om))
        M = np.eye(self.design.n) + np.einsum("ij,kj,jl->kil", self.left, E1, self.right).real
        return M[0] if phi.ndim == 0 else M.reshape(phi.shape + M.shape[-2:])

    def rotate(self, phi, v):
        """expm(Ã φ_k) v_k for φ (N,), v (N, n) -> (N, n).

        Parameters
        ----------
        phi : ndarray
            (N,) arguments.
        v : ndarray
            (N, n) vectors.

        Returns
        -------
        ndarray
            (N, n), complex.
        """
        # v + left diag(e^{−iωφ} − 1) right v: the identity part exactly, the rest through
        # expm1, so that every component keeps its relative precision for small φ (the
        # dilation d(σ) then multiplies components by factors up to e^{|σ|(λmax − λmin)};
        # a plain left diag(e^{−iωφ}) right v leaves an absolute error eps·|v| in every one)
        E1 = np.expm1(-1j * np.multiply.outer(phi, self.om))
        out = v + ((v @ self.right.T) * E1) @ self.left.T
        if self.taylor_limit > 0.0:
            small = np.abs(phi) <= self.taylor_limit
            if np.any(small):
                out[small] = self.taylor(phi[small], v[small])
        return out

    def taylor(self, phi, v, A=None):
        """e^{Aφ_k}v_k = Σ_{j ≤ TAYLOR_TERMS} φ_k^j A^j v_k / j! for |φ|·‖A‖_∞ ≤
        TAYLOR_PHI_MAX (A = Ã by default): (N,), (N, n) -> (N, n), real.

        Parameters
        ----------
        phi : ndarray
            (N,) arguments (within :attr:`taylor_limit`).
        v : ndarray
            (N, n) vectors.
        A : ndarray, optional
            The matrix (default Ã; :attr:`Atilde_z` for the eigen-coordinates of G_d).

        Returns
        -------
        ndarray
            (N, n).
        """
        A = self.Atilde if A is None else A
        phi = np.asarray(phi, dtype=float)[:, None]
        acc = np.array(v, dtype=float)
        term = acc
        for j in range(1, TAYLOR_TERMS + 1):
            term = (term @ A.T) * (phi / j)
            acc = acc + term
        return acc

    def quad_rows(self, tau, s):
        """Where the quadrature form is used: δ_eff = |μ|ρτe^{μs} ≤ quad.delta_switch (as
        μ·s ≤ ln(delta_switch/(|μ|ρτ)); a plain bool for a float s).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : float or array_like
            ln‖x‖_d.

        Returns
        -------
        bool or ndarray
        """
        if self.quad is None:
            return np.zeros(np.shape(s), dtype=bool) if np.ndim(s) else False
        lim = self.quad.mus_limit(tau)
        if np.ndim(s) == 0:
            return math.isfinite(s) and self.mu * s <= lim
        s = np.asarray(s, dtype=float)
        return np.isfinite(s) & (self.mu * s <= lim)

    def kappa(self, deltas: np.ndarray) -> np.ndarray:
        """κ(δ) = ‖F_{δĥ}‖ + ‖L_{δĥ}‖ (P-induced), the cancellation factor of the direct
        formula F y + L Q y at the step δĥ, from one ZOH at ĥ and the dilation identities
        F_{e^{−μs}h} = d(s)F_h d(−s), L likewise (proof of Lemma 1).

        Parameters
        ----------
        deltas : ndarray
            δ values (units of ĥ).

        Returns
        -------
        ndarray
            κ(δ).
        """
        from .sampled import closed_loop_matrices

        d = self.design
        dil = d.dil
        cl = getattr(self, "_cl_hhat", None)
        if cl is None:
            cl = self._cl_hhat = closed_loop_matrices(d, d.hhat)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            s = -np.log(np.asarray(deltas, dtype=float)) / d.mu
        # d(±s) leaves the float range for a small |μ| (s = −ln δ/μ): there the direct
        # formula is hopeless anyway, κ = inf (the quadrature is used)
        lam = float(np.max(np.abs(np.real(dil.lam)))) if np.size(dil.lam) else 1.0
        ok = np.isfinite(s) & (np.abs(s) * max(lam, _C.SCALE_FLOOR) <= _C.DILATION_EXP_MAX)
        out = np.full(np.shape(s), np.inf)
        if np.any(ok):
            D, Dm = dil.d(s[ok]), dil.d(-s[ok])
            out[ok] = dil.opnorm(D @ cl.Fh @ Dm) + dil.opnorm(D @ cl.Lh @ Dm)
        return out

    # ----------------------------------------------------------------- Q_τ
    def Q(self, tau, r):
        """Q_τ(r) of equation (15): (n, n) for scalar r, (N, n, n) for an array r.

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        r : float or array_like
            ‖x‖_d value(s).

        Returns
        -------
        ndarray
            (n, n) or (*r.shape, n, n).
        """
        r = np.asarray(r, dtype=float)
        flat = r.reshape(-1)
        n = self.design.n
        out = np.zeros((flat.size, n, n))
        pos = flat > 0
        if np.any(pos):
            s = np.log(flat[pos])
            sh, alive = self.shat(tau, s)
            idx = np.flatnonzero(pos)[alive]
            s, sh = s[alive], sh[alive]
            if idx.size:
                sigma = s - self.rho * sh
                out[idx] = np.einsum(
                    "kij,kjl,klm->kim", self.dil.d(sigma), self.expm_Atilde(sh), self.dil.d(-s)
                )
        return out[0] if r.ndim == 0 else out.reshape(r.shape + (n, n))

    def advance_from(self, tau, s, y, x=None):
        """Q_τ(e^s) x where y = d(−s)x (unit P-norm), s = ln‖x‖_d; batched (N,), (N, n).

        Returns x(t+τ) (zeros where the trajectory has reached the origin). States where
        :meth:`quad_rows` holds go through the quadrature form, which uses ``x`` itself
        when given (else d(s)y).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : ndarray
            (N,) ln‖x‖_d.
        y : ndarray
            (N, n) d(−s)x.
        x : ndarray, optional
            (N, n) the states themselves.

        Returns
        -------
        ndarray
            (N, n) x(t+τ).
        """
        s = np.asarray(s, dtype=float)
        y = np.asarray(y, dtype=float)
        q = self.quad_rows(tau, s)
        if not np.any(q):
            return self.advance_direct(tau, s, y)
        sh, alive = self.shat(tau, s)
        out = np.zeros_like(y)
        q &= alive
        d = alive & ~q
        if np.any(d):
            out[d] = self._direct(s[d], sh[d], y[d])
        if np.any(q):
            xq = self.dil.apply(s[q], y[q]) if x is None else x[q]
            out[q] = self._advance_quad(tau, s[q], y[q], xq)
        return out

    def advance_direct(self, tau, s, y):
        """:meth:`advance_from` for states where :meth:`quad_rows` does not hold (the caller
        has checked): Q_τ(e^s)x = d(σ)e^{Ãŝ}y, σ = s − ρŝ, zeros where Q_τ = 0.

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : ndarray
            (N,) ln‖x‖_d.
        y : ndarray
            (N, n) d(−s)x.

        Returns
        -------
        ndarray
            (N, n) x(t+τ).
        """
        sh, alive = self.shat(tau, s)
        if alive.all():
            return self._direct(s, sh, y)
        out = np.zeros_like(y)
        if np.any(alive):
            out[alive] = self._direct(s[alive], sh[alive], y[alive])
        return out

    def _direct(self, s, sh, y):
        """d(σ)e^{Ãŝ}y, σ = s − ρŝ, for states where the flow has not stopped."""
        w = self.rotate(sh, y).real
        sig = s - self.rho * sh
        dil = self.dil
        with np.errstate(invalid="ignore"):
            small = float(np.max(np.abs(sig))) * self._lam_max < _C.DILATION_EXP_MAX
        if dil.eigen_ok and dil.real and small:  # d(σ)w = V e^{Λσ} V⁻¹w (as advance1)
            return ((w @ dil.Vinv.T) * np.exp(np.multiply.outer(sig, dil.lam))) @ dil.V.T
        return dil.apply(sig, w)

    # ------------------------------------------------- variation-of-constants form
    def _advance_quad(self, tau, s, y, x):
        """x(t+τ) = e^{Aτ}x + ∫_0^τ e^{A(τ−t)}B u(x(t)) dt by :class:`ClosedLoopQuadrature`
        (e^{At} = Σ_{k<n} t^k A^k/k! exactly, A nilpotent)."""
        q = self.quad
        out = x @ q.expA(tau).T  # e^{Aτ}x
        # ∫_0^τ e^{A(τ−t)}B u dt = τ Σ_j w_j e^{Aτ(1−c_j)}B u_j
        G = tau * q.weights[:, None] * q.expA_B(tau * (1.0 - q.nodes))  # (q, n)
        return out + q.integrate(tau, s, y, G)

    def advance1(self, tau: float, x):
        """Single-state fast path of :meth:`advance`: x (n,), scalar τ -> x(t+τ) (n,).

        Uses Dilation.lognorm1 and :meth:`shat1` (plain floats) and small mat-vecs; agrees
        with :meth:`advance` to rounding (falls back to it at extreme scales).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        x : array_like
            One state (n,).

        Returns
        -------
        ndarray
            (n,) x(t+τ).
        """
        dil = self.dil
        x = np.asarray(x, dtype=float)
        s, y = dil.lognorm1(x)
        sh, alive = self.shat1(float(tau), s)
        if not alive:
            return np.zeros_like(x)
        if self.quad_rows(tau, s):
            return self._advance_quad(float(tau), np.array([s]), y[None], x[None])[0]
        if abs(sh) <= self.taylor_limit:  # as rotate
            w = self.taylor(np.array([sh]), y[None])[0]
        else:
            w = y + ((self.right @ y) * np.expm1(-1j * self.om * sh)) @ self.left.T
        sigma = s - self.rho * sh
        if dil.eigen_ok and dil.real and abs(sigma) * self._lam_max < _C.DILATION_EXP_MAX:
            return dil.V @ (np.exp(dil.lam * sigma) * (dil.Vinv @ w.real))
        return dil.apply(sigma, w.real)

    def advance(self, tau, x):
        """x(t+τ) = Q_τ(‖x‖_d) x (equation (14)) for x (n,) or (N, n).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        x : array_like
            (n,) or (N, n).

        Returns
        -------
        ndarray
            x(t+τ), the shape of ``x``.
        """
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        X = np.atleast_2d(x)
        s, y = self.dil.lognorm(X, return_projection=True)
        out = self.advance_from(tau, s, y, X)
        return out[0] if single else out



class ClosedLoopQuadrature:
    """Cancellation-free integrals along the exact closed loop (one object per design).

    For a state x with s = ln‖x‖_d and y = d(−s)x, the sampling-free input along the
    exact closed loop from x is (Corollary 1, K0 = 0 under Assumption 1)

        u(x(t)) = e^{(1+μ)(s − ρŝ(t))} K e^{Ãŝ(t)} y,

    and what the schemes need over a window [0, τ] is ∫_0^τ G(t) u(x(t)) dt for a
    smooth G: the flow x(t+τ) − e^{Aτ}x (G = e^{A(τ−t)}B, :class:`Flow`), and the
    block W_h⁻¹(Q_{nh} − A_hⁿ)x of the full scheme, whose last row is ũ_h (G =
    W_1⁻¹e^{(n−t/h)A}B/h by variation of constants and W_h = d_*(ln h)W_1, Lemma 5;
    :class:`~homdisc_cli.schemes.sampling.Sampler` and the certificate kernel). Every factor is
    well scaled, whereas the direct formulas subtract terms up to κ times larger than
    the result. Gauss–Legendre nodes τ·c_j, weights τ·w_j (``nodes``, ``weights`` on
    [0, 1]): the integrand is analytic with its nearest singularity at t/τ = 1/δ_eff.

    The switching rule (the only one): a state is evaluated this way iff
    δ_eff = |μ|ρτ‖x‖_d^μ ≤ ``delta_switch``, where ``delta_switch`` is the largest δ
    at which the larger cancellation factor of the direct formulas exceeds
    :data:`QUAD_TOL`/eps: that of the state map, κ(δ) = ‖F_{δĥ}‖ + ‖L_{δĥ}‖
    (:meth:`Flow.kappa`), and that of the consistent control ũ_h, κ_u(δ)
    (``kappa_u_grid``; for n = 1, ũ = (x(τ) − x)/B_h cancels by ≈ 1/δ although κ = 1);
    by homogeneity both are the factors of any state with that δ_eff. One switch for
    the flow, the schemes and the certificate kernel; capped at ``delta_max`` =
    min(QUAD_DELTA_MAX, 2|μ|ρ/ω_max)
    (the rotation e^{Ãŝ} turns by at most 2 rad over the window). The node count is the
    smallest (:meth:`nodes_for`) whose estimated error at ``delta_nodes`` =
    min(delta_max, 2·delta_switch) is below 1e-18 (``nodes`` overrides it).

    Parameters
    ----------
    flow : Flow
        The design's closed-form flow (rotation form and dilation).
    nodes : int, optional
        Number of Gauss–Legendre nodes (default: chosen as described).
    """

    def __init__(self, flow: Flow, nodes: int | None = None):
        d = flow.design
        self.flow, self.n, self.mu, self.rho = flow, d.n, d.mu, d.rho
        n = d.n
        self.Ak = np.stack([np.linalg.matrix_power(d.A, k) / math.factorial(k) for k in range(n)])
        self.AkB = self.Ak @ d.B[:, 0]  # A^k B / k!
        self.K = np.asarray(d.K, dtype=float)[0]
        self.Kl = self.K @ flow.left  # K·left: u = Re Σ_i Kl_i (right y)_i e^{−iω_i ŝ}
        omax = float(np.max(np.abs(flow.om))) if np.size(flow.om) else 0.0
        self.omega_max = omax
        lo, hi, num = QUAD_DELTA_GRID
        self.deltas = np.geomspace(lo, hi, num)
        self._set_rule(QUAD_NODE_CHOICES[0])
        self._error_tables()
        self._choose(nodes)
        # plain-Python copies for inputs1: conjugate mode pairs (ω, −ω) give conjugate
        # terms, so one of each pair counts twice (Re(c e^{kŝ}) + Re(c̄ e^{k̄ŝ}) = 2Re(·))
        # (a mode with ω = 0 exactly contributes e^{0ŝ} − 1 = 0 and is left out)
        om = np.asarray(flow.om)
        tiny = _C.REL_SLACK * max(omax, _C.SCALE_FLOOR)
        keep = [i for i in range(om.size)
                if om[i] != 0 and (np.real(om[i]) > tiny or abs(np.real(om[i])) <= tiny)]
        self.mode_index = keep
        self._fac1 = [2.0 if np.real(om[i]) > tiny else 1.0 for i in keep]
        Kl = np.asarray(self.Kl)
        self._Kl1 = [complex(f * Kl[i]) for f, i in zip(self._fac1, keep, strict=True)]
        self._k1 = [complex(-1j * om[i]) for i in keep]
        self._ab1 = [(k.real, 0.5 * k.imag) for k in self._k1]  # e^{(a+ib)ŝ}: a, b/2
        self._log_coef1 = {}  # τ -> ln(|μ|ρτ), for the single-state loop
        self._inv1, self._ce1 = 1.0 / (self.rho * self.mu), -(1.0 + self.mu) / self.mu
        # the same kept modes for the batched integrate_unit, one tuple per mode: the columns
        # of c = Re, Im of fac·(K·left)_i (right·y)_i as y @ col, b/(2ρμ) and a/(ρμ) (the
        # half angle bŝ/2 and aŝ from ρμ·ŝ)
        self._modes_batch = []
        for i, f, (ar, hb) in zip(keep, self._fac1, self._ab1, strict=True):
            col = f * Kl[i] * np.asarray(flow.right[i])
            self._modes_batch.append((np.ascontiguousarray(col.real),
                                      np.ascontiguousarray(col.imag),
                                      hb * self._inv1, ar * self._inv1, ar != 0.0))

    def _set_rule(self, q: int) -> None:
        from numpy.polynomial.legendre import leggauss

        x, w = leggauss(int(q))
        self.nodes, self.weights = 0.5 * (x + 1.0), 0.5 * w
        self.lnc = np.log(self.nodes)
        self._c1 = self.nodes.tolist()  # plain-float nodes of the single-state loop

    # ------------------------------------------------------ error bounds and the switch
    def _grid_states(self):
        """ln‖x‖_d of δ_eff = δ on the window nĥ for every grid δ whose dilations stay in
        the float range (mask ``ok``): by homogeneity the errors at δ are those of any state
        and step with that δ_eff."""
        d = self.flow.design
        lam = float(np.max(np.abs(np.real(d.dil.lam)))) if np.size(d.dil.lam) else 1.0
        tau = self.n * d.hhat
        s = np.log(self.deltas / (abs(self.mu) * self.rho * tau)) / self.mu
        ok = np.abs(s) * max(lam, 1.0 + abs(self.mu), _C.SCALE_FLOOR) <= _C.DILATION_EXP_MAX
        return tau, s, ok

    def _functional(self, q: int, tau: float, s: np.ndarray, cl):
        """The quadrature form of ũ with q nodes as linear functionals of y at fixed s: rows
        g (D, n) with ũ = g·y, and the rows bounding its rounding Σ_j |G_j||u_j(·)|."""
        fl = self.flow
        n = self.n
        self._set_rule(q)
        from .sampled import w1_solve_expB

        G = n * self.weights * w1_solve_expB(fl.design, n * (1.0 - self.nodes))[:, -1]
        D = s.size
        Y = np.tile(np.eye(n), (D, 1))
        ss = np.repeat(s, n)
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            g = self.integrate(tau, ss, Y, G).reshape(D, n)
            a = self.mu * s + math.log(abs(self.mu) * self.rho * tau)
            absK = np.abs(self.Kl)
            absR = np.abs(fl.right)
            rnd = np.zeros((D, n))
            for j, lc in enumerate(self.lnc):
                sh, _ = fl.shat_log(a + lc)
                E = np.abs(np.exp(-1j * np.multiply.outer(sh, fl.om)))  # (D, n)
                sc = np.exp((1.0 + self.mu) * (s - self.rho * sh))
                rnd += (abs(G[j]) * sc)[:, None] * ((absK[None] * E) @ absR)
        return g, rnd

    def _error_tables(self) -> None:
        """Relative error bounds on the δ grid (relative to ‖g_δ‖, the size of the linear
        functional y ↦ ũ at that δ_eff, so they hold for every direction, not sampled ones):

        - direct formula e_nᵀW⁻¹Q x − e_nᵀW⁻¹A_hⁿx: rounding of each term, c·n·eps·‖|e_nᵀW⁻¹|
          |d(σ)||left||e^{−iωŝ}||right| + |e_nᵀW⁻¹A_hⁿ||d(s)|‖/‖g‖ (c =
          :data:`QUAD_DIRECT_SAFETY`), and at least eps·κ(δ)
          (the state update F y + L Q y of the schemes, :meth:`Flow.kappa`);
        - quadrature with q nodes: rounding n·eps·‖Σ_j|G_j||u_j|‖/‖g‖ plus the truncation
          error ‖g_q − g_{2q}‖/‖g‖ (two node counts: the integrand's smoothness, including
          ‖Ã‖ and the rotation phase, enters through the difference itself).
        """
        from .sampled import closed_loop_matrices

        fl, d = self.flow, self.flow.design
        n, dil, eps = self.n, d.dil, np.finfo(float).eps
        cl = closed_loop_matrices(d, d.hhat)
        tau, s, ok = self._grid_states()
        self._cl, self._tau, self._s, self._ok = cl, tau, s, ok
        Dn = s.size
        self.err_direct = np.full(Dn, np.inf)
        self._gref = {}
        self._rnd = {}
        if not np.any(ok):
            return
        so = s[ok]
        sh, _ = fl.shat(tau, so)
        sigma = so - self.rho * sh
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            Dsig = np.abs(dil.d(sigma))  # (D, n, n)
            Ds = np.abs(dil.d(so))
            E = np.abs(np.exp(-1j * np.multiply.outer(sh, fl.om)))
            LR = np.einsum("ij,dj,jk->dik", np.abs(fl.left), E, np.abs(fl.right))
            r = (np.einsum("j,djk,dkl->dl", np.abs(cl.wn), Dsig, LR)
                 + np.einsum("j,djk->dk", np.abs(cl.wnAhn), Ds))
            g = (np.einsum("j,djk,dkl->dl", cl.wn, dil.d(sigma), fl.expm_Atilde(sh))
                 - np.einsum("j,djk->dk", cl.wnAhn, dil.d(so)))
            gn = np.linalg.norm(g, axis=1)
            ed = QUAD_DIRECT_SAFETY * n * eps * np.linalg.norm(r, axis=1) / gn
            ed = np.maximum(ed, eps * fl.kappa(self.deltas[ok]))
        self.err_direct[ok] = np.where(np.isfinite(ed) & (gn > 0), ed, np.inf)
        self._gnorm = np.full(Dn, np.nan)
        self._gnorm[ok] = gn

    def _quad_errors(self, q: int) -> tuple[np.ndarray, np.ndarray]:
        """(truncation, total) relative error bounds of q nodes on the δ grid."""
        tau, s, ok, cl = self._tau, self._s, self._ok, self._cl
        eps = np.finfo(float).eps
        trunc = np.full(s.size, np.inf)
        tot = np.full(s.size, np.inf)
        if not np.any(ok):
            return trunc, tot
        for qq in (q, 2 * q):
            if qq not in self._gref:
                self._gref[qq] = self._functional(qq, tau, s[ok], cl)
        g, rnd = self._gref[q]
        g2, _ = self._gref[2 * q]
        with np.errstate(over="ignore", invalid="ignore"):
            gn = np.linalg.norm(g2, axis=1)
            tr = np.linalg.norm(g - g2, axis=1) / gn
            rd = self.n * eps * np.linalg.norm(rnd, axis=1) / gn
        trunc[ok] = np.where(np.isfinite(tr), tr, np.inf)
        tot[ok] = np.where(np.isfinite(tr + rd), tr + rd, np.inf)
        return trunc, tot

    def _switch_for(self, q: int) -> tuple[float, float, np.ndarray]:
        """(delta_switch, worst bound, err_quad) for q nodes: the quadrature on the
        contiguous run of grid δ from below where its bound is ≤ QUAD_PREFER × the direct
        one's and its truncation ≤ QUAD_TRUNC_MAX (or its bound ≤ 1e-3 × the direct one's);
        the direct formula above."""
        trunc, tot = self._quad_errors(q)
        # converged (truncation ≤ QUAD_TRUNC_MAX), or in any case far better than the direct
        # formula (long chains: the q-vs-2q difference has a rounding floor above 1e-12)
        good = (tot <= QUAD_PREFER * self.err_direct) & (
            (trunc <= QUAD_TRUNC_MAX) | (tot <= 1e-3 * self.err_direct))
        # below the grid's float range the direct formula is unusable: the quadrature
        good |= ~self._ok & (self.deltas < self.deltas[np.argmax(self._ok)] if np.any(self._ok)
                             else True)
        k = int(np.argmin(good)) if not np.all(good) else good.size
        sw = float(self.deltas[k - 1]) if k > 0 else 0.0
        prof = np.where(np.arange(good.size) < k, tot, self.err_direct)
        fin = prof[np.isfinite(prof)]
        return sw, float(fin.max()) if fin.size else math.inf, tot

    def _choose(self, nodes: int | None) -> None:
        """The node count and the switch: the fewest nodes whose worst error bound over the
        grid is within 2× the best of :data:`QUAD_NODE_CHOICES` (or ``nodes``)."""
        choices = QUAD_NODE_CHOICES if nodes is None else (int(nodes),)
        res = {q: self._switch_for(q) for q in choices}
        best = min(v[1] for v in res.values())
        q = next(q for q in choices if res[q][1] <= 2.0 * best + _C.SCALE_FLOOR)
        self.delta_switch, self.error_bound, self.err_quad = res[q]
        trunc, _ = self._quad_errors(q)
        okt = np.flatnonzero(trunc <= QUAD_TRUNC_MAX)
        self.delta_max = float(self.deltas[okt[-1]]) if okt.size else 0.0
        self.delta_max = max(self.delta_max, self.delta_switch)
        self.delta_nodes = self.delta_switch
        self._set_rule(q)
        self.bands = self._bands(q) if nodes is None else []

    def _bands(self, q: int) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """Fewer-node rules for the single-state path at small δ_eff: for each node count
        qq < q of :data:`QUAD_NODE_CHOICES`, (ln δ_qq, nodes, weights) with δ_qq the largest
        grid δ such that at every grid δ' ≤ δ_qq its error bound (truncation against 2qq
        nodes plus rounding) is within max(2 × that of the q nodes, ``error_bound``): the
        design's stated accuracy is kept. Sorted by qq; a state with ln δ_eff ≤ ln δ_qq
        may use the first such rule."""
        out = []
        _, ref = self._quad_errors(q)
        lim = np.maximum(2.0 * ref, self.error_bound)
        inside = self.deltas <= self.delta_switch * (1.0 + _C.ROUNDOFF_RTOL)
        try:
            for qq in QUAD_NODE_CHOICES:
                if qq >= q:
                    break
                _, tot = self._quad_errors(qq)
                good = (tot <= lim) & inside
                k = int(np.argmin(good)) if not np.all(good) else good.size
                if k > 0:
                    self._set_rule(qq)
                    out.append((math.log(float(self.deltas[k - 1])), self.nodes.copy(),
                                self.weights.copy()))
        finally:
            self._set_rule(q)
        return out

    def nodes_for(self, delta: float, tol: float) -> int:
        """The fewest nodes of :data:`QUAD_NODE_CHOICES` whose truncation error (q against
        2q nodes) is below ``tol`` at every grid δ_eff ≤ ``delta`` (the most if none).

        Parameters
        ----------
        delta : float
            The largest δ_eff the quadrature is used at.
        tol : float
            Relative error.

        Returns
        -------
        int
        """
        keep = self.nodes
        sel = self.deltas <= delta * (1 + _C.ROUNDOFF_RTOL)
        try:
            for q in QUAD_NODE_CHOICES:
                trunc, _ = self._quad_errors(q)
                t = trunc[sel & self._ok]
                if t.size == 0 or float(np.max(t)) <= tol:
                    return q
            return QUAD_NODES_MAX
        finally:
            self._set_rule(keep.size)

    def single_precision(self) -> ClosedLoopQuadrature:
        """The same quadrature with nodes also accurate (to 1e-8) up to δ_eff =
        :data:`QUAD_DELTA_SINGLE`, where single-precision evaluators (the C export)
        switch to it.

        Returns
        -------
        ClosedLoopQuadrature
        """
        q = max(self.nodes.size, self.nodes_for(QUAD_DELTA_SINGLE, QUAD_SINGLE_TRUNC))
        if q == self.nodes.size:
            return self
        other = copy.copy(self)
        other._set_rule(q)
        return other

    @classmethod
    def build(cls, flow: Flow) -> ClosedLoopQuadrature | None:
        """The quadrature of ``flow``'s design, or None outside its setting (single input,
        Assumption 1 and K0 = 0).

        Parameters
        ----------
        flow : Flow
            The design's closed-form flow.

        Returns
        -------
        ClosedLoopQuadrature or None
        """
        d = flow.design
        if not (d.assumption1 and d.K0_zero and d.m == 1):
            return None
        return cls(flow)

    def mus_limit(self, tau: float) -> float:
        """ln(delta_switch / (|μ|ρτ)): the quadrature is used where μ·s ≤ this.

        Parameters
        ----------
        tau : float
            Window length τ > 0.

        Returns
        -------
        float
        """
        if self.delta_switch <= 0:
            return -math.inf
        return math.log(self.delta_switch / (abs(self.mu) * self.rho * tau))

    def expA(self, t):
        """e^{At} = Σ_{k<n} t^k A^k/k! (A nilpotent) for scalar t: (n, n).

        Parameters
        ----------
        t : float
            Time.

        Returns
        -------
        ndarray
        """
        return np.tensordot(float(t) ** np.arange(self.n), self.Ak, axes=1)

    def expA_B(self, t):
        """e^{At}B for an array t (q,): (q, n).

        Parameters
        ----------
        t : array_like
            (q,) times.

        Returns
        -------
        ndarray
        """
        return np.power.outer(np.asarray(t, dtype=float), np.arange(self.n)) @ self.AkB

    def inputs(self, tau, s, y, kval=None, nodes=None):
        """u(x(τc_j)) at every node for states s (N,) (or any shape), y = d(−s)x.

        ``kval(ŝ)`` gives K e^{Ãŝ}y for the states (same shape as s); by default from
        the flow's rotation coordinates of ``y`` (N, n). Returns (q, *s.shape).

        Parameters
        ----------
        tau : float or array_like
            Window(s), broadcast with ``s``.
        s : array_like
            ln‖x‖_d of the states.
        y : ndarray or None
            (N, n) d(−s)x (unused when ``kval`` is given).
        kval : callable, optional
            ŝ ↦ K e^{Ãŝ}y for the states.
        nodes : sequence of float, optional
            The nodes on [0, 1] of a fewer-node rule (:attr:`bands`; default: the rule's own).

        Returns
        -------
        ndarray
        """
        fl = self.flow
        if kval is None:
            ry = np.asarray(y) @ fl.right.T
            ky = np.asarray(y) @ self.K  # K e^{Ãŝ}y = Ky + K(e^{Ãŝ} − I)y, the first term
            # in the original coordinates, the second O(ŝ) through the modes (expm1):
            # no loss of cond(left) at small δ_eff

            def kval(sh):
                return ky + ((ry * np.expm1(-1j * sh[..., None] * fl.om)) @ self.Kl).real

        s = np.asarray(s, dtype=float)
        a = self.mu * s + np.log(abs(self.mu) * self.rho * np.asarray(tau, dtype=float))
        nq = self.nodes.size if nodes is None else len(nodes)
        out = np.empty((nq,) + np.broadcast(s, a).shape)
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            for j, sh in enumerate(self.node_shats(a, nodes)):
                out[j] = np.exp((1.0 + self.mu) * (s - self.rho * sh)) * kval(sh)
        return out

    def integrate(self, tau, s, y, G, kval=None, nodes=None):
        """Σ_j G_j u(x(τc_j)): ``G`` (q,) or (q, m) includes the weights and the interval
        length. Returns s.shape or (*s.shape, m).

        Parameters
        ----------
        tau : float or array_like
            Window(s), broadcast with ``s``.
        s : array_like
            ln‖x‖_d of the states.
        y : ndarray or None
            (N, n) d(−s)x.
        G : array_like
            (q,) or (q, m) weights.
        kval : callable, optional
            As in :meth:`inputs`.
        nodes : sequence of float, optional
            As in :meth:`inputs` (``G`` then holds that rule's weights).

        Returns
        -------
        ndarray
        """
        U = self.inputs(tau, s, y, kval, nodes)
        return np.tensordot(np.moveaxis(U, 0, -1), np.asarray(G), axes=1)

    def node_logs(self, a, nodes=None, out=None) -> np.ndarray:
        """ρμ·ŝ(τc_j) = ln(1 ± δ_eff c_j) at every node for a = ln δ_eff (any shape), stacked:
        log1p of the product δ_eff·c_j (as the single-state loop and the exported C), 0
        where the flow has stopped (μ < 0 and δ_eff c_j ≥ 1) or a is not finite (as
        :meth:`Flow.shat_log`; for μ > 0 and a > 30, ln(1 + e^{a + ln c_j}) in the
        overflow-free form).

        Parameters
        ----------
        a : array_like
            ln δ_eff = ln(|μ|ρτ‖x‖_d^μ).
        nodes : sequence of float, optional
            The nodes on [0, 1] (default: the rule's own).
        out : ndarray, optional
            (q, *a.shape) array to write into.

        Returns
        -------
        ndarray
            (q, *a.shape).
        """
        if nodes is None:
            cs, lcs = self.nodes, self.lnc
        else:
            cs = np.asarray(nodes, dtype=float)
            lcs = np.log(cs)
        a = np.asarray(a, dtype=float)
        cs = cs.reshape((-1,) + (1,) * a.ndim)
        with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
            allfin = bool(a.size and math.isfinite(np.sum(a)))
            fin = None if allfin else np.isfinite(a)
            # δ_eff (0 where a is not finite)
            ed = np.exp(a) if allfin else np.exp(np.where(fin, a, -np.inf))
            lg = np.multiply(cs, ed, out=out)  # δ_eff·c_j
            if self.mu > 0:
                np.log1p(lg, out=lg)
                big = (a > 30.0) if allfin else fin & (a > 30.0)
                if np.any(big):
                    lg[:] = np.where(big, np.logaddexp(0.0, a + lcs.reshape(cs.shape)), lg)
            else:
                stop = None if (lg.size and lg.max() < 1.0) else ~(lg < 1.0)
                np.negative(lg, out=lg)
                np.log1p(lg, out=lg)
                if stop is not None and np.any(stop):
                    lg[stop] = 0.0
        return lg

    def node_shats(self, a, nodes=None) -> list[np.ndarray]:
        """ŝ(τc_j) at every node for a = ln δ_eff (any shape): :meth:`node_logs` / (ρμ).

        Parameters
        ----------
        a : array_like
            ln δ_eff = ln(|μ|ρτ‖x‖_d^μ).
        nodes : sequence of float, optional
            The nodes on [0, 1] (default: the rule's own).

        Returns
        -------
        list of ndarray
            One array of the shape of ``a`` per node.
        """
        return list(self.node_logs(a, nodes) * (1.0 / (self.rho * self.mu)))

    def integrate_unit(self, tau, s, y, G):
        """:meth:`integrate` for weight rows that sum to 1, as those of the consistent
        blocks do (∫₀ⁿ W_1⁻¹e^{(n−σ)A}B dσ = W_1⁻¹B_n = (1, …, 1), B_n = Σ_{j<n} A_1^j B_1,
        integrated exactly by Gauss–Legendre with q ≥ n/2 nodes):

            Σ_j G_j u_j = u_0 + Σ_j G_j (u_j − u_0),

        u_0 = e^{(1+μ)s}Ky the control at the state itself and u_j − u_0 = e^{(1+μ)s}·d_j,
        d_j = expm1(e_j)·Ky + e^{e_j}·m_j, e_j = −(1+μ)ρŝ_j, m_j = Re Σ_i c_i(e^{k_iŝ_j} − 1)
        (k = −iω, c_i = (K·left)_i (right·y)_i), an O(δ_eff) quantity formed without
        cancellation: the weights' own cancellation (Σ|G_j| ≫ 1 for long chains) then
        multiplies only the small part. The arithmetic is that of the single-state loop
        (:meth:`inputs1_unit`): one mode of each conjugate pair (twice), modes with ω = 0
        left out, e^{ibŝ} − 1 = −2sin²(bŝ/2) + 2i·sin(bŝ/2)cos(bŝ/2); vectorized over the
        nodes, the modes and the states.

        Parameters
        ----------
        tau : float or array_like
            Window(s), broadcast with ``s``.
        s : array_like
            ln‖x‖_d of the states.
        y : ndarray
            (N, n) d(−s)x.
        G : array_like
            (q,) or (q, m) weights, every column summing to 1.

        Returns
        -------
        ndarray
        """
        s = np.asarray(s, dtype=float)
        if np.ndim(tau) == 0:
            a = self.mu * s + math.log(abs(self.mu) * self.rho * float(tau))
        else:
            a = self.mu * s + np.log(abs(self.mu) * self.rho * np.asarray(tau, dtype=float))
        shape = a.shape
        a = a.reshape(-1)
        if s.shape != shape:
            s = np.broadcast_to(s, shape)
        s = s.reshape(-1)
        Y = np.asarray(y, dtype=float).reshape(a.size, self.n)
        ky = Y @ self.K
        G = np.asarray(G, dtype=float)
        N = a.size
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            if G.ndim == 1 and N <= QUAD_CHUNK:  # one weight row, one chunk
                acc = G @ self._unit_terms(a, Y, ky)
                acc += ky
                base = np.multiply(s, 1.0 + self.mu)
                np.exp(base, out=base)
                acc *= base
                return acc.reshape(shape)
            G2 = G.reshape(G.shape[0], -1)  # (q, m)
            acc = np.empty((N, G2.shape[1]))
            # in chunks of states through per-thread scratch arrays (no fresh pages per call)
            for i in range(0, N, QUAD_CHUNK):
                j = min(N, i + QUAD_CHUNK)
                acc[i:j] = (G2.T @ self._unit_terms(a[i:j], Y[i:j], ky[i:j])).T  # Σ_j G_j d_j
            out = np.exp((1.0 + self.mu) * s)[:, None] * (ky[:, None] + acc)
        return out.reshape(shape + G.shape[1:])

    def _unit_terms(self, a, Y, ky):
        """d_j of :meth:`integrate_unit` at every node for states a = ln δ_eff (N,), y (N, n),
        Ky (N,): (q, N), a view into this thread's scratch arrays (valid until the next
        call)."""
        q, N = self.nodes.size, a.size
        L, E, T, W, M, X, Z = (b[: q * N].reshape(q, N) for b in _scratch(7, q * N))
        self.node_logs(a, out=L)  # ρμ·ŝ_j
        # (the caller, integrate_unit, ignores over/under/invalid)
        np.multiply(L, self._ce1, out=E)
        np.expm1(E, out=E)  # expm1(e_j), e_j = −(1+μ)ρŝ_j
        M.fill(0.0)  # m_j = Re Σ_i c_i(e^{(a_i+ib_i)ŝ_j} − 1)
        for colr, coli, thc, arc, gen in self._modes_batch:
            cr, ci = Y @ colr, Y @ coli
            np.multiply(L, 0.5 * thc, out=T)  # the quarter angle φ = bŝ/4
            if float(np.max(np.abs(T))) <= QUAD_TAN_MAX:
                # t = tan φ: e^{ibŝ} − 1 = (−8t² + 4it(1 − t²))/(1 + t²)², one tan for
                # the pair (within 3 ulps of |e^{ibŝ} − 1| for |φ| ≤ QUAD_TAN_MAX)
                np.tan(T, out=T)
                np.multiply(T, T, out=W)
                np.subtract(1.0, W, out=X)
                np.add(1.0, W, out=Z)
                Z *= Z
                W *= -8.0
                W /= Z  # Re(e^{ibŝ} − 1)
                T *= X
                T *= 4.0
                T /= Z  # Im(e^{ibŝ} − 1)
            else:
                T *= 2.0  # the half angle bŝ/2
                np.sin(T, out=W)
                np.cos(T, out=T)
                np.multiply(T, W, out=T)
                T *= 2.0  # Im(e^{ibŝ} − 1) = 2 sin cos
                np.multiply(W, W, out=W)
                W *= -2.0  # Re(e^{ibŝ} − 1) = −2 sin²
            if gen:  # e^{(a+ib)ŝ} − 1 = expm1(aŝ)(1 + (e^{ibŝ} − 1)) + (e^{ibŝ} − 1)
                np.multiply(L, arc, out=X)
                np.expm1(X, out=X)
                np.add(W, 1.0, out=Z)
                Z *= X
                Z += W
                W, Z = Z, W
                X *= T
                T += X
            W *= cr
            M += W
            T *= ci
            M -= T
        np.add(E, 1.0, out=T)  # e^{e_j}
        M *= T
        E *= ky
        M += E
        return M

    def inputs1_unit(self, tau: float, s: float, ry, ky: float, g, nodes=None):
        """Single-state form of :meth:`integrate_unit` in plain floats, for weights ``g``
        summing to 1: Σ_j g_j u_j = e^{(1+μ)s}(Ky + Σ_j g_j d_j), d_j = (u_j − u_0)/e^{(1+μ)s};
        None outside the quadrature's range (as :meth:`inputs1`).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : float
            ln‖x‖_d.
        ry : sequence of complex
            Rotation coordinates of y of the modes ``mode_index``.
        ky : float
            K y.
        g : sequence of float
            One weight per node.
        nodes : sequence of float, optional
            The nodes of ``g`` on [0, 1] (default: the rule's own).

        Returns
        -------
        float or None
        """
        r = self._node_terms1(tau, s, ry, ky, g, nodes)
        if r is None:
            return None
        return math.exp((1.0 + self.mu) * s) * (ky + r)

    def _node_terms1(self, tau: float, s: float, ry, ky=None, g=None, nodes=None):
        """The one plain-float loop over the nodes behind :meth:`inputs1_unit` and
        :meth:`inputs1`; None outside the quadrature's range (δ_eff ≥ 1, or e^{(1+μ)s}
        beyond the double range).

        At node j, ρμ·ŝ(τc_j) = ln(1 ± δ_eff c_j) (log1p of the product, as the exported
        C) and m_j = Re Σ_i c_i (e^{(a_i+ib_i)ŝ} − 1), so K e^{Ãŝ}y = Ky + m_j, with
        e^{ib} − 1 = 2i sin(b/2)e^{ib/2}. Without ``ky``: [(ρμ·ŝ_j, m_j)]; with ``ky`` and
        ``g``: Σ_j g_j d_j, d_j = expm1(e_j)·Ky + e^{e_j}·m_j, e_j = −(1+μ)ρŝ_j (the unit form
        of :meth:`integrate_unit`). ``nodes``: the plain-float nodes of ``g``'s rule (default:
        the rule's own, ``_c1``)."""
        mu = self.mu
        la = self._log_coef1.get(tau)
        if la is None:
            la = self._log_coef1[tau] = math.log(abs(mu) * self.rho * tau)
        a = mu * s + la  # ln δ_eff
        if not (a < 0.0 and (1.0 + mu) * s < EXP_SUM_MAX):
            return None
        log1p, expm1, sin, cos = math.log1p, math.expm1, math.sin, math.cos
        inv = self._inv1  # 1/(ρμ)
        ed = math.exp(a) if mu > 0 else -math.exp(a)  # ±δ_eff: ρμ·ŝ_j = ln(1 ± δ_eff c_j)
        rot, gen = [], []  # pure rotation modes (a_i = 0), and the others
        for k, r, (ar, hb) in zip(self._Kl1, ry, self._ab1, strict=True):
            c = k * r
            if ar == 0.0:
                rot.append((c.real, c.imag, hb))
            else:
                gen.append((c.real, c.imag, ar, hb))
        unit = ky is not None
        if nodes is None:
            nodes = self._c1
        if unit:
            exp, ce = math.exp, self._ce1  # −(1+μ)/μ
            acc = 0.0
        else:
            out = []
            g = nodes
        for cj, gj in zip(nodes, g, strict=True):
            lg = log1p(ed * cj)  # ρμ·ŝ(τc_j)
            sh = lg * inv
            m = 0.0
            for cr, ci, hb in rot:  # Re c(e^{ib} − 1) = −2 sin(b/2)(Re c sin(b/2) + Im c cos(b/2))
                sn = sin(hb * sh)
                m -= 2.0 * sn * (cr * sn + ci * cos(hb * sh))
            for cr, ci, ar, hb in gen:
                sn = sin(hb * sh)
                er, ei = -2.0 * sn * sn, 2.0 * sn * cos(hb * sh)
                ea = expm1(ar * sh)
                m += cr * (ea * (1.0 + er) + er) - ci * (ea * ei + ei)
            if unit:
                e = ce * lg  # −(1+μ)ρŝ_j
                acc += gj * (expm1(e) * ky + exp(e) * m)
            else:
                out.append((lg, m))
        return acc if unit else out

    def inputs1(self, tau: float, s: float, ry, ky: float) -> list[float] | None:
        """Single-state :meth:`inputs` in plain floats (no numpy call): the fast path of
        the schemes' per-sample control.

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : float
            ln‖x‖_d.
        ry : sequence of complex
            Rotation coordinates of y = d(−s)x (``flow.right @ y``) of the modes
            ``mode_index`` (one of each conjugate pair).
        ky : float
            K y.

        Returns
        -------
        list of float or None
            u(x(τc_j)) for the nodes; None outside the quadrature's range (δ_eff ≥ 1 or
            an overflowing factor: use :meth:`inputs`).
        """
        terms = self._node_terms1(tau, s, ry)
        if terms is None:
            return None
        mu, e1, exp = self.mu, 1.0 + self.mu, math.exp
        return [exp(e1 * (s - lg / mu)) * (ky + m) for lg, m in terms]

    def integrate1(self, tau: float, s: float, y, G):
        """Single-state :meth:`integrate` (plain floats over the nodes, see :meth:`inputs1`).

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : float
            ln‖x‖_d.
        y : ndarray
            (n,) d(−s)x.
        G : array_like
            (q,) or (q, m) weights.

        Returns
        -------
        ndarray
        """
        u = self.inputs1(tau, s, (self.flow.right[self.mode_index] @ y).tolist(),
                         float(self.K @ y))
        if u is None:
            return self.integrate(tau, np.array([s]), np.asarray(y)[None], G)[0]
        return np.asarray(u) @ G
