"""Sampled-time implementations of the homogeneous controller (section "Discretization of
Homogeneous Control" of the paper, section 4).

- zero-order hold (equation (18)): A_h = e^{hA}, B_h = ∫₀ʰ e^{sA} B ds;
- W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] (equation (20));
- schemes: ``explicit`` (equation (41)), ``full`` (equation (21)), ``consistent``
  (equation (22)), ``semi_implicit`` (HCS Toolbox ``si_hpc``, a comparator),
  ``continuous`` (sampling-free reference, exact via Q_τ).

Everything that depends only on (design, h) is computed once in :class:`Sampler`.
"""

from __future__ import annotations

import cmath
import math
import operator

import numpy as np
from scipy.linalg import expm

from .control import continuous_control, continuous_control1, gain_matrix
from .errors import DesignError
from .flow import Flow
from .registry import SAMPLER_SCHEMES, SCHEMES, check_name
from .scheme import Scheme as SchemeProtocol

#: states whose window nh is small relative to their time scale (δ_eff = |μ|ρ·nh·‖x‖_d^μ
#: at most Sampler.quad_delta ≤ QUAD_DELTA) use the cancellation-free quadrature form of
#: ũ_h; quad_delta is where the direct formula starts to lose more than QUAD_TOL
QUAD_DELTA = 0.1
QUAD_TOL = 1e-11
QUAD_GRID = (0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001)
#: Gauss–Legendre nodes of that form (error ~ δ_eff^{2q−n}: rounding level)
QUAD_NODES = 12


def zoh(A, B, h: float):
    """(A_h, B_h) of equation (18) from one expm of the augmented (n+m)×(n+m) matrix."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    return E[:n, :n], E[:n, n:]


def zoh_integral(A, h: float):
    """∫₀ʰ e^{sA} ds (the one-sample effect of a constant additive perturbation)."""
    n = np.asarray(A).shape[0]
    return zoh(A, np.eye(n), h)[1]


def controllability_Wh(Ah, Bh):
    """W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] of equation (20)."""
    n = Ah.shape[0]
    cols, c = [], Bh
    for _ in range(n):
        cols.append(c)
        c = Ah @ c
    return np.hstack(cols)


class Sampler:
    """Everything of the consistent discretization that depends only on (design, h).

    Attributes: ``h``, ``Ah``, ``Bh``, ``Wh``, ``Wh_inv``, ``Ahn`` (A_h^n), ``wn``
    (e_nᵀW_h⁻¹), ``wnAhn`` (e_nᵀW_h⁻¹A_h^n), ``Lh``, ``Fh`` (equation (24)), ``flow``,
    ``hhat`` (equation (29)), ``F_nilpotency_residual`` (‖F_h^n‖ in the P-norm).
    """

    def __init__(self, design, h: float, flow: Flow | None = None):
        if not h > 0:
            raise DesignError(f"h: sampling period must be > 0 (got {h})")
        if design.m != 1:
            raise DesignError("the full/consistent schemes are single-input; use homdisc_cli.multi")
        self.design, self.h, self.n = design, float(h), design.n
        n = self.n
        self.Ah, self.Bh = zoh(design.A, design.B, h)
        self.Wh = controllability_Wh(self.Ah, self.Bh)
        if design.assumption1:
            # Lemma lem:main, eq:Wh: W_h = d_*(ln h) W_1 with d_* the dilation for mu = -1
            # (generator I - G0): a well-conditioned inverse even for tiny h.
            A1, B1 = zoh(design.A, design.B, 1.0)
            W1 = controllability_Wh(A1, B1)
            self.Wh_inv = np.linalg.solve(W1, expm(-np.log(h) * (np.eye(n) - design.G0)))
        else:
            if np.linalg.cond(self.Wh) > 1e14:
                raise DesignError(
                    "W_h is singular to working precision (uncontrollable sampled pair)"
                )
            self.Wh_inv = np.linalg.inv(self.Wh)
        self.Ahn = np.linalg.matrix_power(self.Ah, n)
        self.wn = self.Wh_inv[-1].copy()
        self.wnAhn = self.wn @ self.Ahn
        self.Lh = np.outer(self.Bh[:, 0], self.wn)
        self.Fh = self.Ah - self.Lh @ self.Ahn
        self.flow = flow if flow is not None else Flow(design)
        self.tau = n * self.h
        self.hhat = 1.0 / (abs(design.mu) * design.rho * n)
        Fn = np.linalg.matrix_power(self.Fh, n)
        self.F_nilpotency_residual = float(
            np.linalg.norm(design.dil.Ph @ Fn @ design.dil.Pmh, 2)
        )
        # plain-Python tables of consistent_u1: with y = V z (Dilation.lognorm1_z),
        # e_nᵀW_h⁻¹ Q_τ(e^s) x = Re Σ_i a_i e^{λ_i σ} Σ_j Mc_ij e^{k_j ŝ} Σ_l R_jl z_l,
        # a = e_nᵀW_h⁻¹ V, Mc = V⁻¹ left, R = right V, k = −iω (Flow.expm_Atilde)
        dil, fl = design.dil, self.flow
        self._u1 = None
        if dil.eigen_ok and dil.real:
            self._u1 = (
                (self.wn @ dil.V).tolist(),
                (dil.Vinv @ fl.left).astype(complex).tolist(),
                (fl.right @ dil.V).astype(complex).tolist(),
                [complex(-1j * o) for o in np.asarray(fl.om).tolist()],
                dil.lam.tolist(),
                self.wnAhn.tolist(),
                float(np.max(np.abs(dil.lam))),
            )
        self._setup_quadrature()

    # ---------------------------------------------------- cancellation-free form
    def _setup_quadrature(self):
        """Tables of the quadrature form of equations (21) / (22).

        By variation of constants and equation (44) (W_h = d_*(ln h) W_1, d_*(−ln h)e^{τA} =
        e^{(τ/h)A}d_*(−ln h), d_*(−ln h)B = B/h; Lemma 5),

            W_h⁻¹(Q_{nh}(‖x‖_d) − A_hⁿ)x = ∫_0^n W_1⁻¹ e^{(n−σ)A} B u(x(hσ)) dσ,

        with u(x(t)) = e^{(1+μ)(s−ρŝ(t))} K e^{Ãŝ(t)} d(−s)x along the exact closed loop
        (Corollary 1; s = ln‖x‖_d, K0 = 0 under Assumption 1). Every factor is well
        scaled, whereas the direct formula subtracts two terms ~κ times larger than the
        result, κ ~ δ_eff^{−(n−1)}, δ_eff = |μ|ρ·nh·‖x‖_d^μ (the window nh over the time
        scale of the state): at ‖x‖ ~ 1e100 (μ < 0) or 1e−100 (μ > 0) it returns noise.
        Gauss–Legendre in σ is exact to rounding where δ_eff ≤ QUAD_DELTA (the integrand
        is analytic with its nearest singularity at σ = n/δ_eff).
        """
        d = self.design
        self._quad = None
        K0_zero = float(np.abs(d.K0).max()) <= 1e-13 * (1.0 + float(np.abs(d.K).max()))
        if not (d.assumption1 and K0_zero):
            return
        from numpy.polynomial.legendre import leggauss

        n = self.n
        xg, wg = leggauss(QUAD_NODES)
        sig = 0.5 * n * (xg + 1.0)
        A1, B1 = zoh(d.A, d.B, 1.0)
        W1inv = np.linalg.inv(controllability_Wh(A1, B1))
        G = np.stack([W1inv @ expm((n - sj) * d.A) @ d.B[:, 0] for sj in sig])  # (q, n)
        fl = self.flow
        self._quad = (
            self.h * sig,  # t_j
            0.5 * n * wg[:, None] * G,  # weights ⊗ W_1⁻¹e^{(n−σ_j)A}B
            (d.K[0] @ fl.left),  # K·left (complex row)
        )
        self._deff_coef = abs(d.mu) * d.rho * self.tau  # δ_eff = coef·e^{μs}
        self._mus_switch = math.log(QUAD_DELTA / self._deff_coef)  # used while calibrating
        self.quad_delta = self._calibrate_quad()
        self._mus_switch = math.log(self.quad_delta / self._deff_coef)

    def _calibrate_quad(self) -> float:
        """The δ_eff below which the quadrature form is used: the largest grid value
        (≤ QUAD_DELTA) where the direct formula, measured against the quadrature form on a
        few fixed unit-sphere states, is off by more than QUAD_TOL relative; the direct
        formula (cheaper) is kept above it."""
        d = self.design
        V = np.random.default_rng(12345).normal(size=(8, self.n))
        V = V / d.dil.pnorm(V)[:, None]
        for deff in QUAD_GRID:
            if deff > QUAD_DELTA:
                continue
            s = np.full(V.shape[0], np.log(deff / self._deff_coef) / d.mu)
            X = d.dil.apply(s, V)
            if not np.all(np.isfinite(X)):
                return QUAD_DELTA
            sx, y = d.dil.lognorm(X, return_projection=True)
            direct = self.flow.advance_from(self.tau, sx, y) @ self.wn - X @ self.wnAhn
            quad = self._block_quad(sx, y)[:, -1]
            if np.max(np.abs(direct - quad)) > QUAD_TOL * np.max(np.abs(quad)):
                return float(deff)
        return float(QUAD_GRID[-1])

    def _quad_rows(self, s):
        """Mask of states (s = ln‖x‖_d) evaluated by the quadrature form: δ_eff ≤ quad_delta,
        i.e. μ·s ≤ ln(quad_delta / coef) (a comparison on s; plain bool for a float s)."""
        if self._quad is None:
            return np.zeros(np.shape(s), dtype=bool) if np.ndim(s) else False
        if np.ndim(s) == 0:
            return math.isfinite(s) and self.design.mu * s <= self._mus_switch
        s = np.asarray(s, dtype=float)
        return np.isfinite(s) & (self.design.mu * s <= self._mus_switch)

    def _block_quad(self, s, y):
        """W_h⁻¹(Q_{nh}(e^s) − A_hⁿ)x by quadrature, for s (N,), y = d(−s)x (N, n) -> (N, n)."""
        tj, Gw, Kl = self._quad
        fl, mu, rho = self.flow, self.design.mu, self.design.rho
        ry = y @ fl.right.T  # (N, n) rotation coordinates of y
        out = np.zeros((s.size, self.n))
        with np.errstate(over="ignore", under="ignore"):
            for t, g in zip(tj, Gw, strict=True):
                sh, _ = fl.shat(t, s)
                uj = np.exp((1.0 + mu) * (s - rho * sh)) * (
                    (ry * np.exp(-1j * np.multiply.outer(sh, fl.om))) @ Kl
                ).real
                out += uj[:, None] * g[None, :]
        return out

    def _block_quad1(self, s: float, y):
        """Single-state :meth:`_block_quad` (vectorized over the nodes): (n,)."""
        tj, Gw, Kl = self._quad
        fl, mu, rho = self.flow, self.design.mu, self.design.rho
        with np.errstate(over="ignore", under="ignore"):
            sh, _ = fl.shat(tj, s)
            uj = np.exp((1.0 + mu) * (s - rho * sh)) * (
                np.exp(np.multiply.outer(sh, -1j * fl.om)) @ (Kl * (fl.right @ y))
            ).real
        return uj @ Gw

    # -------------------------------------------------------------- pieces
    def Qx(self, x):
        """Q_{nh}(‖x‖_d) x, batched (N, n)."""
        return self.flow.advance(self.tau, x)

    def consistent_u(self, x):
        """ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_h^n) x (equation (22)): (N,) for (N, n).

        States with δ_eff ≤ QUAD_DELTA use the cancellation-free quadrature form
        (:meth:`_setup_quadrature`), the others the direct formula.
        """
        return self._blocks(x, last_only=True)

    def _blocks(self, x, last_only: bool):
        x = np.asarray(x, dtype=float)
        X = np.atleast_2d(x)
        s, y = self.design.dil.lognorm(X, return_projection=True)
        q = self._quad_rows(s)
        if last_only:
            out = np.empty(X.shape[0])
        else:
            out = np.empty_like(X)
        d = ~q
        if np.any(d):
            Qx = self.flow.advance_from(self.tau, s[d], y[d], X[d])
            out[d] = (
                Qx @ self.wn - X[d] @ self.wnAhn
                if last_only
                else (Qx - X[d] @ self.Ahn.T) @ self.Wh_inv.T
            )
        if np.any(q):
            blk = self._block_quad(s[q], y[q])
            out[q] = blk[:, -1] if last_only else blk
        return out[0] if x.ndim == 1 else out

    def consistent_u1(self, x) -> float:
        """Single-state fast path of :meth:`consistent_u`: ũ_h(x) for x (n,) as a float.

        Plain-Python scalars (Dilation.lognorm1_z, Flow.shat1 and the small tables built in
        ``__init__``): no numpy call on the way; agrees with the batch path to rounding.
        Extreme scales (|σ|·max|λ| ≥ 600) and G_d without a real eigendecomposition go
        through Flow.advance1 (overflow-safe).
        """
        x = np.asarray(x, dtype=float)
        t = self._u1
        if t is None:
            return float(self.wn @ self.flow.advance1(self.tau, x) - self.wnAhn @ x)
        a, Mc, R, k, lam, wl, lam_max = t
        xl = x.reshape(-1).tolist()
        lin = sum(map(operator.mul, wl, xl))
        s, z = self.design.dil.lognorm1_z(x)
        if z is None:
            return 0.0 - lin
        if self._quad is not None and self._quad_rows(s):
            y = np.array(z) if self.design.dil._V_identity else self.design.dil.V @ np.array(z)
            return float(self._block_quad1(s, y)[-1])
        fl = self.flow
        sh, alive = fl.shat1(self.tau, s)
        if not alive:
            return 0.0 - lin
        sigma = s - fl.rho * sh
        if abs(sigma) * lam_max >= 600.0:
            return float(self.wn @ fl.advance1(self.tau, x)) - lin
        w = [cmath.exp(kj * sh) * sum(map(operator.mul, Rj, z))
             for kj, Rj in zip(k, R, strict=True)]
        q = 0.0
        for ai, li, Mi in zip(a, lam, Mc, strict=True):
            q += ai * math.exp(li * sigma) * sum(map(operator.mul, Mi, w)).real
        return q - lin

    def full_block1(self, x):
        """Single-state fast path of :meth:`full_block`: (n,) -> (n,)."""
        x = np.asarray(x, dtype=float)
        if self._quad is not None:
            s, y = self.design.dil.lognorm1(x)
            if self._quad_rows(s):
                return self._block_quad1(s, y)
        return self.Wh_inv @ (self.flow.advance1(self.tau, x) - self.Ahn @ x)

    def full_block(self, x):
        """Stacked [u_{k+n−1}; …; u_k] = W_h⁻¹(Q_{nh}(‖x‖_d) − A_h^n) x (equation (21));
        quadrature form where δ_eff ≤ QUAD_DELTA, as :meth:`consistent_u`."""
        return self._blocks(x, last_only=False)

    def consistent_gain(self, r):
        """K̃_h(r) = e_nᵀW_h⁻¹(Q_{nh}(r) − A_h^n): (n,) for scalar r, (N, n) for an array."""
        Q = self.flow.Q(self.tau, r)
        return np.einsum("j,...jk->...k", self.wn, Q) - self.wnAhn

    def M(self, r):
        """M_h(r) = F_h + L_h Q_{nh}(r) (closed loop x_{k+1} = M_h(‖x_k‖_d) x_k)."""
        Q = self.flow.Q(self.tau, r)
        return self.Fh + np.einsum("ij,...jk->...ik", self.Lh, Q)

    def z(self, x):
        """One step of the consistent closed loop, equation (26): z_h(x) = M_h(‖x‖_d) x."""
        x = np.asarray(x, dtype=float)
        X = np.atleast_2d(x)
        out = X @ self.Fh.T + (self.Qx(X) @ self.wn)[:, None] * self.Bh[:, 0]
        return out[0] if x.ndim == 1 else out


# ---------------------------------------------------------------------- schemes
class Scheme(SchemeProtocol):
    """Base of the single-input schemes; implements :class:`homdisc_cli.scheme.Scheme`.

    A sampled-time controller: ``control(x)`` gives u_k for the measured x_k.

    ``batch(X)`` evaluates a stateless scheme on (N, n) states -> (N, m).
    ``exact_flow`` marks the sampling-free reference (the simulator then propagates
    with Q_h instead of the zero-order hold).
    """

    name = "scheme"
    stateful = False
    exact_flow = False

    def __init__(self, design, h: float, sampler: Sampler | None = None):
        self.design, self.h = design, float(h)
        self.sampler = sampler

    def reset(self):
        """Forget any internal state (start of a new trajectory)."""

    def batch(self, X):
        raise NotImplementedError

    def control(self, x):
        return self.batch(np.asarray(x, dtype=float)[None])[0]


class ExplicitScheme(Scheme):
    """u_k = u(x_k), equation (41)."""

    name = "explicit"

    def batch(self, X):
        return continuous_control(self.design, np.atleast_2d(X))

    def control(self, x):
        return continuous_control1(self.design, x)


class ContinuousScheme(ExplicitScheme):
    """Sampling-free closed loop (reference): u(t) = u(x(t)), propagated exactly by Q_τ.

    ``advance(tau, x)`` is the exact closed-loop flow x(t+τ) = Q_τ(‖x‖_d)x (Corollary 1);
    ``continuous(x)`` is u(x), for simulators that must integrate the loop themselves
    (e.g. under an additive perturbation).
    """

    name = "continuous"
    exact_flow = True

    def __init__(self, design, h, sampler=None):
        super().__init__(design, h, sampler)
        self.flow = sampler.flow if sampler is not None else Flow(design)

    def advance(self, tau, x):
        if np.ndim(x) == 1 and np.ndim(tau) == 0:
            return self.flow.advance1(tau, x)
        return self.flow.advance(tau, x)

    def continuous(self, x):
        return continuous_control1(self.design, x)


class ConsistentScheme(Scheme):
    """u_k = ũ_h(x_k) = K̃_h(‖x_k‖_d) x_k, equation (22)."""

    name = "consistent"

    def batch(self, X):
        return self.sampler.consistent_u(np.atleast_2d(X))[:, None]

    def control(self, x):
        return np.array([self.sampler.consistent_u1(x)])


class FullScheme(Scheme):
    """Equation (21): every n samples, the n inputs computed from x_k."""

    name = "full"
    stateful = True

    def __init__(self, design, h, sampler=None):
        super().__init__(design, h, sampler)
        self._queue: list[np.ndarray] = []

    def reset(self):
        self._queue = []

    def batch(self, X):
        raise DesignError("the full scheme is stateful; call control() sample by sample")

    def control(self, x):
        if not self._queue:
            block = self.sampler.full_block1(x)
            # block = [u_{k+n-1}, ..., u_k]: apply in time order
            self._queue = [np.array([b]) for b in block[::-1]]
        return self._queue.pop(0)


class SemiImplicitScheme(Scheme):
    """HCS Toolbox ``si_hpc``: u_k = K_x (I − h(A + B K_x))⁻¹ x_k with K_x the homogeneous gain."""

    name = "semi_implicit"

    def control(self, x):
        d = self.design
        x = np.asarray(x, dtype=float)
        s, _ = d.dil.lognorm1(x)
        if math.isfinite(s):
            e = (1.0 + d.mu) * s
            scale = math.exp(e) if e < 709.0 else math.inf
            with np.errstate(over="ignore", invalid="ignore"):
                Kx = d.K0 + scale * (d.K @ d.dil.d(-s))
        else:
            Kx = d.K0
        with np.errstate(all="ignore"):
            Msys = np.eye(d.n) - self.h * (d.A + d.B @ Kx)
            return Kx @ np.linalg.solve(Msys, x)

    def batch(self, X):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        d = self.design
        Kx = gain_matrix(d, X)  # (N, m, n)
        Acl = d.A[None] + np.einsum("ij,kjl->kil", d.B, Kx)
        Msys = np.eye(d.n)[None] - self.h * Acl
        with np.errstate(all="ignore"):
            z = np.linalg.solve(Msys, X[:, :, None])[:, :, 0]
            return np.einsum("kij,kj->ki", Kx, z)


_CLASSES = {
    "explicit": ExplicitScheme,
    "full": FullScheme,
    "consistent": ConsistentScheme,
    "semi_implicit": SemiImplicitScheme,
    "continuous": ContinuousScheme,
}


def make_scheme(name: str, design, h: float, sampler: Sampler | None = None) -> Scheme:
    """Build scheme ``name`` (one of :data:`SCHEMES`) for (design, h)."""
    check_name(name, SCHEMES, "scheme", error=DesignError)
    needs_sampler = name in SAMPLER_SCHEMES
    if needs_sampler and sampler is None:
        sampler = Sampler(design, h)
    if name == "continuous" and design.mu == 0:
        raise DesignError("the continuous reference needs mu != 0")
    return _CLASSES[name](design, h, sampler)
