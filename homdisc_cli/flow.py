"""Closed-form flow of the continuous closed loop, Corollary 1 (equations (15), (16)).

x(t+τ) = Q_τ(‖x(t)‖_d) x(t) with, for r > 0 and 1 + μρτ r^μ > 0,

    Q_τ(r) = d(ln r) expm(−ρ G_d ŝ) expm(Ã ŝ) d(−ln r),  ŝ = ln(1 + μρτ r^μ)/(ρμ),

Ã = A + B(K0 + K) + ρ G_d, and Q_τ(r) = 0 otherwise (μ < 0: the origin is reached).

Since d(ln r) and expm(−ρG_dŝ) commute, Q_τ(r) = d(σ) expm(Ãŝ) d(−ln r) with
σ = ln r − ρŝ, which keeps every factor well scaled for huge or tiny r.
From equation (10), ÃX + XÃᵀ = 0, so S = X^{-1/2} Ã X^{1/2} is skew-symmetric and
expm(Ãφ) = X^{1/2} R(φ) X^{-1/2} with the rotation R(φ) = expm(Sφ) (equation (17), with
its misprint corrected: X^{-1/2}ÃX^{1/2}, not X^{1/2}ÃX^{-1/2}, is skew). iS is Hermitian:
its eigendecomposition iS = U Ω Uᴴ is computed once and R(φ) = U e^{−iΩφ} Uᴴ for any batch of φ.
"""

from __future__ import annotations

import math

import numpy as np

from .linalg import spd_sqrt

#: states with δ_eff = |μ|ρτ‖x‖_d^μ at most this are advanced by the variation-of-constants
#: quadrature (Flow._setup_quadrature) instead of the closed form
FLOW_QUAD_DELTA = 1e-2
FLOW_QUAD_NODES = 12


class Flow:
    """Precomputed closed-form flow for a :class:`~homdisc_cli.design.Design` (μ ≠ 0)."""

    def __init__(self, design):
        if design.mu == 0:
            raise ValueError("the closed-form flow needs mu != 0")
        self.design = design
        self.mu, self.rho = design.mu, design.rho
        self.dil = design.dil
        At = design.Atilde
        self.Atilde = At
        Xh, Xmh = spd_sqrt(design.X)
        S = Xmh @ At @ Xh
        self.skew_residual = float(np.linalg.norm(S + S.T) / max(np.linalg.norm(S), 1e-300))
        if self.skew_residual < 1e-8:
            Sk = 0.5 * (S - S.T)
            om, U = np.linalg.eigh(1j * Sk)
            self.om = om  # R(φ) = U diag(e^{-i om φ}) Uᴴ
            self.left = Xh @ U  # expm(Ãφ) = left diag(e^{-i om φ}) right
            self.right = U.conj().T @ Xmh
            self.exact_rotation = True
        else:  # X, Y do not satisfy eq:LMI exactly: general eigendecomposition of Ã
            w, V = np.linalg.eig(At)
            self.om = 1j * w  # e^{wφ} = e^{-i(iw)φ}
            self.left, self.right = V, np.linalg.inv(V)
            self.exact_rotation = False
        self._setup_quadrature()
        self._lam_max = float(np.max(np.abs(self.dil.lam)))

    # ----------------------------------------------------------------- pieces
    def shat(self, tau, s):
        """ŝ(τ, r) with s = ln r, and a mask of where Q_τ(r) ≠ 0 (equation (15)). Overflow-safe."""
        mu, rho = self.mu, self.rho
        s = np.asarray(s, dtype=float)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            a = mu * s + np.log(abs(mu) * rho * tau)  # ln(|μ|ρτ r^μ)
            if mu > 0:
                lg = np.logaddexp(0.0, a)  # ln(1 + e^a)
                alive = np.isfinite(s)
            else:
                alive = (a < 0) & np.isfinite(s)
                lg = np.where(alive, np.log(-np.expm1(np.minimum(a, -1e-300))), -np.inf)
        return lg / (rho * mu), alive

    def shat1(self, tau: float, s: float) -> tuple[float, bool]:
        """Scalar :meth:`shat` (one τ, one s = ln r) in plain floats: (ŝ, alive)."""
        mu, rho = self.mu, self.rho
        if not math.isfinite(s):
            return 0.0, False
        a = mu * s + math.log(abs(mu) * rho * tau)  # ln(|μ|ρτ r^μ)
        if mu > 0:
            lg = a + math.log1p(math.exp(-a)) if a > 0 else math.log1p(math.exp(a))
            return lg / (rho * mu), True
        if a >= 0:
            return -math.inf, False
        return math.log(-math.expm1(a)) / (rho * mu), True

    def expm_Atilde(self, phi):
        """expm(Ã φ) for scalar phi -> (n, n) or array phi -> (N, n, n)."""
        phi = np.asarray(phi, dtype=float)
        E = np.exp(-1j * np.multiply.outer(phi.reshape(-1), self.om))
        M = np.einsum("ij,kj,jl->kil", self.left, E, self.right).real
        return M[0] if phi.ndim == 0 else M.reshape(phi.shape + M.shape[-2:])

    def rotate(self, phi, v):
        """expm(Ã φ_k) v_k for φ (N,), v (N, n) -> (N, n)."""
        E = np.exp(-1j * np.multiply.outer(phi, self.om))
        return ((v @ self.right.T) * E) @ self.left.T

    # ----------------------------------------------------------------- Q_τ
    def Q(self, tau, r):
        """Q_τ(r) of equation (15): (n, n) for scalar r, (N, n, n) for an array r."""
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

        Returns x(t+τ) (zeros where the trajectory has reached the origin). States whose
        δ_eff = |μ|ρτ‖x‖_d^μ ≤ FLOW_QUAD_DELTA go through :meth:`_advance_quad`, which uses
        ``x`` itself when given (else d(s)y).
        """
        s = np.asarray(s, dtype=float)
        y = np.asarray(y, dtype=float)
        sh, alive = self.shat(tau, s)
        out = np.zeros_like(y)
        q = alive & self._quad_rows(tau, s)
        d = alive & ~q
        if np.any(d):
            w = self.rotate(sh[d], y[d]).real
            out[d] = self.dil.apply(s[d] - self.rho * sh[d], w)
        if np.any(q):
            out[q] = self._advance_quad(tau, s[q], y[q], None if x is None else x[q])
        return out

    # ------------------------------------------------- variation-of-constants form
    def _setup_quadrature(self):
        """x(t+τ) = e^{Aτ}x + ∫_0^τ e^{A(τ−t)} B u(x(t)) dt with u(x(t)) =
        e^{(1+μ)(s−ρŝ(t))} K e^{Ãŝ(t)} d(−s)x (K0 = 0, A nilpotent: Assumption 1).

        For a state far from the time scale τ (δ_eff = |μ|ρτ‖x‖_d^μ small: ‖x‖ huge for
        μ < 0, tiny for μ > 0) the closed form d(σ)e^{Ãŝ}d(−s)x amplifies the rounding of
        its slow components by up to e^{(λmax−λmin)|s|}; this form is well scaled (the
        state barely moves on its own time scale), and e^{At} = Σ_{k<n} t^k A^k/k! is exact.
        Gauss–Legendre in t (the integrand is analytic, nearest singularity at t/τ = 1/δ_eff).
        """
        d = self.design
        self._quad = None
        K0_zero = float(np.abs(d.K0).max()) <= 1e-13 * (1.0 + float(np.abs(d.K).max()))
        if not (d.assumption1 and K0_zero and d.m == 1):
            return
        from math import factorial

        from numpy.polynomial.legendre import leggauss

        n = d.n
        Ak = [np.linalg.matrix_power(d.A, k) / factorial(k) for k in range(n)]
        xg, wg = leggauss(FLOW_QUAD_NODES)
        self._quad = (
            np.stack(Ak),  # A^k/k!
            np.stack([a @ d.B[:, 0] for a in Ak]),  # A^k B/k!
            0.5 * (xg + 1.0),  # nodes on [0, 1] (t = τ·node)
            0.5 * wg,
            d.K[0] @ self.left,
        )

    def _quad_rows(self, tau, s):
        """δ_eff = |μ|ρτ e^{μs} ≤ FLOW_QUAD_DELTA, as μ·s ≤ ln(FLOW_QUAD_DELTA/(|μ|ρτ))."""
        if self._quad is None:
            return np.zeros(np.shape(s), dtype=bool) if np.ndim(s) else False
        lim = math.log(FLOW_QUAD_DELTA / (abs(self.mu) * self.rho * tau))
        if np.ndim(s) == 0:
            return math.isfinite(s) and self.mu * s <= lim
        s = np.asarray(s, dtype=float)
        return np.isfinite(s) & (self.mu * s <= lim)

    def _advance_quad(self, tau, s, y, x=None):
        """x(t+τ) by the variation-of-constants quadrature (see _setup_quadrature)."""
        Ak, AkB, nodes, wts, Kl = self._quad
        n = self.design.n
        mu, rho = self.mu, self.rho
        x = self.dil.apply(s, y) if x is None else np.asarray(x, dtype=float)
        powers = tau ** np.arange(n)
        out = np.einsum("k,kij,Nj->Ni", powers, Ak, x)  # e^{Aτ}x
        ry = y @ self.right.T
        with np.errstate(over="ignore", under="ignore"):
            for c, w in zip(nodes, wts, strict=True):
                t = tau * c
                sh, _ = self.shat(t, s)
                u = np.exp((1.0 + mu) * (s - rho * sh)) * (
                    (ry * np.exp(-1j * np.multiply.outer(sh, self.om))) @ Kl
                ).real
                g = ((tau - t) ** np.arange(n)) @ AkB  # e^{A(τ−t)}B
                out += (tau * w) * u[:, None] * g[None, :]
        return out

    def advance1(self, tau: float, x):
        """Single-state fast path of :meth:`advance`: x (n,), scalar τ -> x(t+τ) (n,).

        Uses Dilation.lognorm1 and :meth:`shat1` (plain floats) and small mat-vecs; agrees
        with :meth:`advance` to rounding (falls back to it at extreme scales).
        """
        dil = self.dil
        x = np.asarray(x, dtype=float)
        s, y = dil.lognorm1(x)
        sh, alive = self.shat1(float(tau), s)
        if not alive:
            return np.zeros_like(x)
        if self._quad is not None and self._quad_rows(tau, s):
            return self._advance_quad(float(tau), np.array([s]), y[None], x[None])[0]
        w = ((self.right @ y) * np.exp(-1j * self.om * sh)) @ self.left.T
        sigma = s - self.rho * sh
        if dil.eigen_ok and dil.real and abs(sigma) * self._lam_max < 600.0:
            return dil.V @ (np.exp(dil.lam * sigma) * (dil.Vinv @ w.real))
        return dil.apply(sigma, w.real)

    def advance(self, tau, x):
        """x(t+τ) = Q_τ(‖x‖_d) x (equation (14)) for x (n,) or (N, n)."""
        x = np.asarray(x, dtype=float)
        single = x.ndim == 1
        X = np.atleast_2d(x)
        s, y = self.dil.lognorm(X, return_projection=True)
        out = self.advance_from(tau, s, y, X)
        return out[0] if single else out

