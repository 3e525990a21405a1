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

import cmath
import math

import numpy as np

from .linalg import spd_sqrt

#: the quadrature form is used where the direct formula loses more than this (relative):
#: eps·κ(δ_eff) > QUAD_TOL (see :class:`ClosedLoopQuadrature`)
QUAD_TOL = 1e-12
#: ... but never above this δ_eff (the quadrature's own range of accuracy)
QUAD_DELTA_MAX = 0.2
#: most Gauss–Legendre nodes (chosen per design for an error ≤ 1e-18 at the largest δ_eff)
QUAD_NODES_MAX = 16
#: single-precision evaluators (the C export) use the quadrature up to this δ_eff
QUAD_DELTA_SINGLE = 0.5


class Flow:
    """Precomputed closed-form flow for a :class:`~homdisc_cli.design.Design` (μ ≠ 0).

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
        else:  # X, Y do not satisfy equation (10) exactly: general eigendecomposition of Ã
            w, V = np.linalg.eig(At)
            self.om = 1j * w  # e^{wφ} = e^{-i(iw)φ}
            self.left, self.right = V, np.linalg.inv(V)
            self.exact_rotation = False
        self.quad = ClosedLoopQuadrature.build(self)
        self._lam_max = float(np.max(np.abs(self.dil.lam)))

    # ----------------------------------------------------------------- pieces
    def shat_log(self, a):
        """ŝ from a = ln(|μ|ρτ r^μ) = ln δ_eff, and the mask where Q_τ(r) ≠ 0.

        ŝ = ln(1 + μρτ r^μ)/(ρμ) of Corollary 1, evaluated without overflow or
        cancellation (``logaddexp`` for μ > 0, ``expm1`` for μ < 0); 0 where Q_τ(r) = 0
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
                lg = np.log(-np.expm1(np.minimum(a, -1e-300)))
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
        with np.errstate(over="ignore", invalid="ignore"):
            return self.shat_log(self.mu * s + np.log(abs(self.mu) * self.rho * tau))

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
        a = mu * s + math.log(abs(mu) * rho * tau)  # ln(|μ|ρτ r^μ)
        if mu > 0:
            lg = a + math.log1p(math.exp(-a)) if a > 0 else math.log1p(math.exp(a))
            return lg / (rho * mu), True
        if a >= 0:
            return 0.0, False
        return math.log(-math.expm1(a)) / (rho * mu), True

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
        E = np.exp(-1j * np.multiply.outer(phi.reshape(-1), self.om))
        M = np.einsum("ij,kj,jl->kil", self.left, E, self.right).real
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
        E = np.exp(-1j * np.multiply.outer(phi, self.om))
        return ((v @ self.right.T) * E) @ self.left.T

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
        from .sampling import closed_loop_matrices

        d = self.design
        dil = d.dil
        cl = closed_loop_matrices(d, d.hhat)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            s = -np.log(np.asarray(deltas, dtype=float)) / d.mu
        # d(±s) leaves the float range for a small |μ| (s = −ln δ/μ): there the direct
        # formula is hopeless anyway, κ = inf (the quadrature is used)
        lam = float(np.max(np.abs(np.real(dil.lam)))) if np.size(dil.lam) else 1.0
        ok = np.isfinite(s) & (np.abs(s) * max(lam, 1e-300) <= 600.0)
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
        sh, alive = self.shat(tau, s)
        out = np.zeros_like(y)
        q = alive & self.quad_rows(tau, s)
        d = alive & ~q
        if np.any(d):
            w = self.rotate(sh[d], y[d]).real
            out[d] = self.dil.apply(s[d] - self.rho * sh[d], w)
        if np.any(q):
            xq = self.dil.apply(s[q], y[q]) if x is None else x[q]
            out[q] = self._advance_quad(tau, s[q], y[q], xq)
        return out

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
        w = ((self.right @ y) * np.exp(-1j * self.om * sh)) @ self.left.T
        sigma = s - self.rho * sh
        if dil.eigen_ok and dil.real and abs(sigma) * self._lam_max < 600.0:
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
    :class:`~homdisc_cli.sampling.Sampler` and the certificate kernel). Every factor is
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
        from numpy.polynomial.legendre import leggauss

        d = flow.design
        self.flow, self.n, self.mu, self.rho = flow, d.n, d.mu, d.rho
        n = d.n
        self.Ak = np.stack([np.linalg.matrix_power(d.A, k) / math.factorial(k) for k in range(n)])
        self.AkB = self.Ak @ d.B[:, 0]  # A^k B / k!
        self.Kl = d.K[0] @ flow.left  # K·left: u = Re Σ_i Kl_i (right y)_i e^{−iω_i ŝ}
        omax = float(np.max(np.abs(flow.om))) if np.size(flow.om) else 0.0
        self.omega_max = omax
        self.delta_max = QUAD_DELTA_MAX
        if omax > 0:
            self.delta_max = min(QUAD_DELTA_MAX, 2.0 * abs(d.mu) * d.rho / omax)
        self.deltas = np.geomspace(self.delta_max, 1e-8, 81)
        self.kappa_grid = flow.kappa(self.deltas)
        # the control's own factor, from a provisional (generous) node set
        x, w = leggauss(QUAD_NODES_MAX)
        self.nodes, self.weights = 0.5 * (x + 1.0), 0.5 * w
        self.lnc = np.log(self.nodes)
        self.kappa_u_grid = self._control_kappa(self.deltas)
        over = np.finfo(float).eps * np.maximum(self.kappa_grid, self.kappa_u_grid) > QUAD_TOL
        self.delta_switch = float(self.deltas[np.argmax(over)]) if np.any(over) else 0.0
        # nodes: error ~ max(ϱ^{−2q}, (φ/4)^{2q}/(2q)!), ϱ ≈ 4/δ the Bernstein ellipse
        # through the singularity, φ the rotation phase over the window
        self.delta_nodes = min(self.delta_max, 2.0 * self.delta_switch) or self.delta_max

        q = self.nodes_for(self.delta_nodes, 1e-18)
        x, w = leggauss(q if nodes is None else int(nodes))
        self.nodes, self.weights = 0.5 * (x + 1.0), 0.5 * w
        self.lnc = np.log(self.nodes)
        # plain-Python copies for inputs1
        self._lnc1 = self.lnc.tolist()
        self._Kl1 = [complex(v) for v in np.asarray(self.Kl).tolist()]
        self._k1 = [complex(-1j * o) for o in np.asarray(flow.om).tolist()]

    def _control_kappa(self, deltas: np.ndarray) -> np.ndarray:
        """κ_u(δ), the cancellation factor of the direct consistent control
        ũ = e_nᵀW_h⁻¹Q_{nh}x − e_nᵀW_h⁻¹A_hⁿx (equation (22)) at δ_eff = δ:
        Σ_v (|w Q v| + |w A_hⁿ v|) / Σ_v |ũ(v)| over the coordinate axes and their sum
        scaled to ‖v‖_d^μ = δ (window nĥ; by homogeneity the factor of any step), with ũ
        from the current nodes (accurate for δ ≤ delta_max). inf where the scaling leaves
        the float range or ũ vanishes (the quadrature is used there)."""
        from .sampling import closed_loop_matrices

        d = self.flow.design
        n, dil = d.n, d.dil
        cl = closed_loop_matrices(d, d.hhat)
        tau = n * d.hhat
        G = n * self.weights * np.linalg.solve(cl.W1, self.expA_B(n * (1.0 - self.nodes)).T)[-1]
        V = np.vstack([np.eye(n), np.ones((1, n))])
        _, Y = dil.lognorm(V, return_projection=True)
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            s = np.log(np.asarray(deltas, dtype=float)) / d.mu
        lam = float(np.max(np.abs(np.real(dil.lam)))) if np.size(dil.lam) else 1.0
        out = np.full(np.shape(s), np.inf)
        for k, sk in enumerate(np.ravel(s)):
            if not (np.isfinite(sk) and abs(sk) * max(lam, 1e-300) <= 600.0):
                continue
            X = Y @ dil.d(sk).T
            u = self.integrate(tau, np.full(len(Y), sk), Y, G)
            wa = X @ cl.wnAhn
            den = float(np.sum(np.abs(u)))
            if den > 0:
                out.flat[k] = float(np.sum(np.abs(u + wa) + np.abs(wa))) / den
        return out

    def nodes_for(self, delta: float, tol: float) -> int:
        """The fewest nodes (at most :data:`QUAD_NODES_MAX`) whose Gauss–Legendre error
        estimate max(ϱ^{−2q}, (φ/4)^{2q}/(2q)!) at δ_eff = ``delta`` is below ``tol``
        (ϱ ≈ 4/δ the Bernstein ellipse through the singularity, φ the rotation phase).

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
        phase = self.omega_max * delta / (abs(self.mu) * self.rho)

        def err(q: int) -> float:
            try:
                return max((4.0 / delta) ** (-2 * q),
                           (phase / 4.0) ** (2 * q) / math.factorial(2 * q))
            except OverflowError:  # a tiny |μ|: the phase estimate leaves the float range
                return math.inf

        q = max(4, (self.n + 1) // 2 + 2)
        while q < QUAD_NODES_MAX and err(q) > tol:
            q += 1
        return q

    def single_precision(self) -> ClosedLoopQuadrature:
        """The same quadrature with nodes also accurate (to 1e-8) up to δ_eff =
        :data:`QUAD_DELTA_SINGLE`, where single-precision evaluators (the C export)
        switch to it.

        Returns
        -------
        ClosedLoopQuadrature
        """
        q = max(self.nodes.size, self.nodes_for(QUAD_DELTA_SINGLE, 1e-8))
        return self if q == self.nodes.size else ClosedLoopQuadrature(self.flow, nodes=q)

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

    def inputs(self, tau, s, y, kval=None):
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

        Returns
        -------
        ndarray
        """
        fl = self.flow
        if kval is None:
            ry = np.asarray(y) @ fl.right.T

            def kval(sh):
                return ((ry * np.exp(-1j * sh[..., None] * fl.om)) @ self.Kl).real

        s = np.asarray(s, dtype=float)
        a = self.mu * s + np.log(abs(self.mu) * self.rho * np.asarray(tau, dtype=float))
        out = np.empty((self.nodes.size,) + np.broadcast(s, a).shape)
        with np.errstate(over="ignore", under="ignore", invalid="ignore"):
            for j, lc in enumerate(self.lnc):
                sh, _ = fl.shat_log(a + lc)
                out[j] = np.exp((1.0 + self.mu) * (s - self.rho * sh)) * kval(sh)
        return out

    def integrate(self, tau, s, y, G, kval=None):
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

        Returns
        -------
        ndarray
        """
        U = self.inputs(tau, s, y, kval)
        return np.tensordot(np.moveaxis(U, 0, -1), np.asarray(G), axes=1)

    def inputs1(self, tau: float, s: float, ry) -> list[float] | None:
        """Single-state :meth:`inputs` in plain floats (no numpy call): the fast path of
        the schemes' per-sample control.

        Parameters
        ----------
        tau : float
            Window length τ > 0.
        s : float
            ln‖x‖_d.
        ry : sequence of complex
            Rotation coordinates of y = d(−s)x (``flow.right @ y``).

        Returns
        -------
        list of float or None
            u(x(τc_j)) for the nodes; None outside the quadrature's range (δ_eff ≥ 1 or
            an overflowing factor: use :meth:`inputs`).
        """
        mu, rho = self.mu, self.rho
        a = mu * s + math.log(abs(mu) * rho * tau)  # ln δ_eff
        e1 = 1.0 + mu
        if not (a < 0.0 and e1 * s < 700.0):
            return None
        c = [k * r for k, r in zip(self._Kl1, ry, strict=True)]
        cexp, exp, log, log1p, expm1 = cmath.exp, math.exp, math.log, math.log1p, math.expm1
        inv = 1.0 / (rho * mu)
        out = []
        for lc in self._lnc1:
            aj = a + lc
            lg = log1p(exp(aj)) if mu > 0 else log(-expm1(aj))  # ρμ·ŝ(τc_j); aj < 0
            sh = lg * inv
            val = 0.0
            for ci, ki in zip(c, self._k1, strict=True):
                val += (ci * cexp(ki * sh)).real
            out.append(exp(e1 * (s - lg / mu)) * val)
        return out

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
        u = self.inputs1(tau, s, (self.flow.right @ y).tolist())
        if u is None:
            return self.integrate(tau, np.array([s]), np.asarray(y)[None], G)[0]
        return np.asarray(u) @ G
