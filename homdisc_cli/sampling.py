"""Sampled-time implementations of the homogeneous controller (section "Discretization of
Homogeneous Control" of the paper; SPEC §6).

- zero-order hold (eq:dicrete_model): A_h = e^{hA}, B_h = ∫₀ʰ e^{sA} B ds;
- W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] (eq:W);
- schemes: ``explicit`` (eq:exp_dicr), ``full`` (eq:hom_consist_full), ``consistent``
  (eq:hom_consist_reduced), ``semi_implicit`` (HCS Toolbox ``si_hpc``, a comparator),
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

SCHEMES = ("explicit", "full", "consistent", "semi_implicit", "continuous")


def zoh(A, B, h: float):
    """(A_h, B_h) of eq:dicrete_model from one expm of the augmented (n+m)×(n+m) matrix."""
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
    """W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] of eq:W."""
    n = Ah.shape[0]
    cols, c = [], Bh
    for _ in range(n):
        cols.append(c)
        c = Ah @ c
    return np.hstack(cols)


class Sampler:
    """Everything of the consistent discretization that depends only on (design, h).

    Attributes: ``h``, ``Ah``, ``Bh``, ``Wh``, ``Wh_inv``, ``Ahn`` (A_h^n), ``wn``
    (e_nᵀW_h⁻¹), ``wnAhn`` (e_nᵀW_h⁻¹A_h^n), ``Lh``, ``Fh`` (eq:Lh_Fh), ``flow``,
    ``hhat`` (eq:hat_h), ``F_nilpotency_residual`` (‖F_h^n‖ in the P-norm).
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

    # -------------------------------------------------------------- pieces
    def Qx(self, x):
        """Q_{nh}(‖x‖_d) x, batched (N, n)."""
        return self.flow.advance(self.tau, x)

    def consistent_u(self, x):
        """ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_h^n) x (eq:hom_consist_reduced): (N,) for (N, n)."""
        x = np.asarray(x, dtype=float)
        return self.Qx(x) @ self.wn - x @ self.wnAhn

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
        return self.Wh_inv @ (self.flow.advance1(self.tau, x) - self.Ahn @ x)

    def full_block(self, x):
        """Stacked [u_{k+n−1}; …; u_k] = W_h⁻¹(Q_{nh}(‖x‖_d) − A_h^n) x (eq:hom_consist_full)."""
        x = np.asarray(x, dtype=float)
        return (self.Qx(x) - x @ self.Ahn.T) @ self.Wh_inv.T

    def consistent_gain(self, r):
        """K̃_h(r) = e_nᵀW_h⁻¹(Q_{nh}(r) − A_h^n): (n,) for scalar r, (N, n) for an array."""
        Q = self.flow.Q(self.tau, r)
        return np.einsum("j,...jk->...k", self.wn, Q) - self.wnAhn

    def M(self, r):
        """M_h(r) = F_h + L_h Q_{nh}(r) (closed loop x_{k+1} = M_h(‖x_k‖_d) x_k)."""
        Q = self.flow.Q(self.tau, r)
        return self.Fh + np.einsum("ij,...jk->...ik", self.Lh, Q)

    def z(self, x):
        """One step of the consistent closed loop, eq:disc_time_z: z_h(x) = M_h(‖x‖_d) x."""
        x = np.asarray(x, dtype=float)
        X = np.atleast_2d(x)
        out = X @ self.Fh.T + (self.Qx(X) @ self.wn)[:, None] * self.Bh[:, 0]
        return out[0] if x.ndim == 1 else out


# ---------------------------------------------------------------------- schemes
class Scheme:
    """A sampled-time controller: ``control(x)`` gives u_k for the measured x_k.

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
    """u_k = u(x_k), eq:exp_dicr."""

    name = "explicit"

    def batch(self, X):
        return continuous_control(self.design, np.atleast_2d(X))

    def control(self, x):
        return continuous_control1(self.design, x)


class ContinuousScheme(ExplicitScheme):
    """Sampling-free closed loop (reference): u(t) = u(x(t)), propagated exactly by Q_τ.

    ``advance(tau, x)`` is the exact closed-loop flow x(t+τ) = Q_τ(‖x‖_d)x (cor:hom_solution);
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
    """u_k = ũ_h(x_k) = K̃_h(‖x_k‖_d) x_k, eq:hom_consist_reduced."""

    name = "consistent"

    def batch(self, X):
        return self.sampler.consistent_u(np.atleast_2d(X))[:, None]

    def control(self, x):
        return np.array([self.sampler.consistent_u1(x)])


class FullScheme(Scheme):
    """eq:hom_consist_full: every n samples, the n inputs computed from x_k."""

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
    if name not in _CLASSES:
        raise DesignError(f"unknown scheme {name!r}; use one of {', '.join(SCHEMES)}")
    needs_sampler = name in ("full", "consistent")
    if needs_sampler and sampler is None:
        sampler = Sampler(design, h)
    if name == "continuous" and design.mu == 0:
        raise DesignError("the continuous reference needs mu != 0")
    return _CLASSES[name](design, h, sampler)
