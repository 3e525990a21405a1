"""The trajectory kernel of the certificate: one step of Θ_k for all δ and samples at once.

The per-δ matrices come from the base ones through the dilation identities of the proof
of Lemma 1, F_{e^{−μs}h} = d(s) F_h d(−s) and L_{e^{−μs}h} = d(s) L_h d(−s), so that
only one ZOH is computed. The trajectories are iterated in the eigen-coordinates of G_d
(real and simple under Assumption 1), where d(s) is diagonal: one vectorized Newton
solve of ‖d(−s)y‖ = 1 per step gives both ln‖y‖_d and the projection d(−s)y needed by
Q_{nδĥ}. A trajectory that reaches 0 (μ < 0) keeps the value 0; one that leaves the
floating point range or produces NaN is counted as diverged and gets the value +inf.
"""

from __future__ import annotations

import copy
import math

import numpy as np

from ..core import constants as _C
from ..core.flow import Flow
from ..schemes.sampling import Sampler

__all__ = [
    "CHUNK_STATES",
    "UNIT_EXP_TOL",
]

#: states with max |coordinate| below e^{_LOG_ZERO} are treated as the origin, above
#: e^{_LOG_HUGE} as diverged
_LOG_ZERO, _LOG_HUGE = _C.LOG_ZERO, _C.LOG_HUGE
#: |a ŝ| at and below which e^{aŝ} is taken as 1 (a: the rounding of an imaginary
#: eigenvalue's real part; the factor is 1 to below this relative error)
UNIT_EXP_TOL = 1e-18
#: the series of the kernel's matrices is truncated once a term's bound is below this times
#: the smallest step (relative to the double precision of the sum: far below it)
SERIES_TRUNC = 1e-18
#: number of states (δ rows × samples) iterated together (keeps arrays cache-sized)
CHUNK_STATES = 1 << 15


class _Kernel:
    qbands: list = []  # fewer-node quadrature rules (set with the quadrature)

    """One step of Θ_k for all δ and samples at once, in eigen-coordinates of G_d.

    A state y ∈ ℝⁿ is stored as c = V⁻¹y, as a list of n arrays of shape (D, N)
    (δ, sample): elementwise arithmetic on contiguous arrays, with the n×n algebra written
    out (n is small), is several times faster than batched matrix products here.
    In these coordinates d(s) = diag(e^{λs}) and ‖y‖² = cᵀHc with H = VᵀPV.
    """

    def __init__(self, design, flow: Flow, base: Sampler, deltas: np.ndarray):
        dil = design.dil
        self.dil = dil
        self.n, self.mu, self.rho = design.n, design.mu, design.rho
        n = self.n
        self.lam = dil.lam.astype(float)
        V, Vinv = dil.V, dil.Vinv
        self.V, self.Vinv = V, Vinv
        hhat = design.hhat
        # per δ: s_δ with e^{−μ s_δ} h₀ = δ ĥ;  F_δ = d(s_δ) F₀ d(−s_δ), L_δ likewise
        # (proof of Lemma 1)
        self.s_delta = -np.log(deltas * hhat / base.h) / self.mu
        E = np.exp(np.multiply.outer(self.s_delta, self.lam))  # (D, n) e^{λ s_δ}
        Fc0 = Vinv @ base.Fh @ V
        self.Fc = Fc0[None] * E[:, :, None] / E[:, None, :]  # (D, n, n)
        # L₀ = b₀ w₀ᵀ with b₀ = B_{h₀}, w₀ = e_nᵀ W_{h₀}⁻¹ (rank one)
        b0, w0 = base.Bh[:, 0], base.wn
        self.bc = (Vinv @ b0)[None] * E  # (D, n)
        self.wc = (w0 @ V)[None] / E  # (D, n)
        self.lndelta = np.log(deltas)[:, None]  # ln(|μ|ρ τ_δ) with τ_δ = nδĥ
        self.tau_delta = (n * design.hhat) * deltas[:, None]
        # rotation expm(Ãφ), in eigen-coordinates: real block form when Ã is X-skew
        self.real_rot = False
        if flow.exact_rotation:
            rot = _real_rotation(design)
            if rot is not None:
                left, right, self.blocks = rot
                self.left, self.right = Vinv @ left, right @ V
                self.real_rot = True
        if not self.real_rot:
            self.om = np.asarray(flow.om)
            self.left = Vinv @ flow.left
            self.right = flow.right @ V
            # one mode of each conjugate pair (ω, −ω̄), counted twice, and the real modes
            # once: the pairing of ClosedLoopQuadrature's single-state tables
            q = flow.quad
            self._mode_pairs = [] if q is None else list(zip(q.mode_index, q._fac1, strict=True))
        # cancellation factor of the direct formula F_δ y + L_δ Q y, per δ row
        self.kappa_direct = flow.kappa(deltas)
        self._setup_quadrature(design, flow, base, deltas * hhat)

    # -- the cancellation-free form of ũ_h far from the time scale of the step
    def _setup_quadrature(self, design, flow: Flow, base: Sampler, steps: np.ndarray):
        """ũ_h(y) by the closed-loop quadrature of ``flow`` (:class:`ClosedLoopQuadrature`,
        the last row of the base sampler's table: W_1 does not depend on h), on the states
        its switching rule selects (δ_eff = δ‖y‖_d^μ ≤ delta_switch). The state update
        there is y + (A_h − I)y + B_h ũ, with A_h − I = A·hφ₁(hA), B_h = hφ₁(hA)B (no
        cancellation); ``quad`` flags the δ rows whose unit-sphere states use it."""
        n, V, Vinv = self.n, self.V, self.Vinv
        D = steps.size
        q = flow.quad
        self.flow = flow
        self.delta_switch = 0.0 if q is None else q.delta_switch
        deltas = np.exp(self.lndelta[:, 0])
        self.quad = deltas <= self.delta_switch
        self.Eq = np.zeros((D, n, n))  # eigen-coordinates of A_h − I
        self.bq = np.zeros((D, n))  # eigen-coordinates of B_h
        if self.delta_switch <= 0:
            return
        self.qG = base.quad_G[:, -1]  # e_nᵀ of the weights ⊗ W_1⁻¹e^{(n−σ_j)A}B
        # the fewer-node rules at small δ_eff (ln δ_eff limit, e_nᵀ weights, nodes)
        self.qbands = [(lim, np.asarray(g), c) for lim, g, c in base._quad_bands1]
        self.kl = (np.asarray(design.K, dtype=float)[0] @ V) @ self.left  # K V · left
        A = np.asarray(design.A, dtype=float)
        b = np.asarray(design.B, dtype=float)[:, 0]
        # h φ₁(hA) = Σ_k h^{k+1} A^k/(k+1)! (a finite sum for nilpotent A; the series is
        # exact for any A and converges fast for the small h where it is used)
        nA = float(np.linalg.norm(A, 2))
        hphi = np.zeros((D, n, n))
        Ak = np.eye(n)
        coef = steps.copy()
        for k in range(200):
            hphi += coef[:, None, None] * Ak[None]
            Ak = Ak @ A
            coef = coef * steps / (k + 2)
            tail = float(np.max(coef)) * nA ** (k + 1)
            if not Ak.any() or tail <= SERIES_TRUNC * float(np.min(steps)):
                break
        self.Eq = np.einsum("ij,jk,dkl,lm->dim", Vinv, A, hphi, V)
        self.bq = np.einsum("ij,djk,k->di", Vinv, hphi, b)

    def _u_quad(self, s, t, tau):
        """ũ for states with s = ln‖y‖_d, t = right·z (z = d(−s)y, eigen-coordinates),
        windows τ (broadcast with s). Each state takes the fewest-node rule of
        ClosedLoopQuadrature.bands that covers its δ_eff (as the single-state control),
        the full rule otherwise."""
        bands = self.qbands
        if bands:
            shape = np.broadcast_shapes(np.shape(s), np.shape(tau))
            with np.errstate(divide="ignore", invalid="ignore"):
                a = self.mu * np.asarray(s, dtype=float) + np.log(
                    abs(self.mu) * self.rho * np.asarray(tau, dtype=float))
            grp = np.full(shape, len(bands))
            for k in range(len(bands) - 1, -1, -1):  # the first band that covers a state
                grp[np.broadcast_to(a <= bands[k][0], shape)] = k
            ks = np.unique(grp)
            if ks.size > 1 or ks[0] < len(bands):
                S = np.broadcast_to(s, shape)
                T = np.broadcast_to(tau, shape)
                tt = [np.broadcast_to(ti, shape) for ti in t]
                out = np.empty(shape)
                for k in ks.tolist():
                    m = grp == k
                    G, nodes = (self.qG, None) if k == len(bands) else bands[k][1:]
                    out[m] = self._u_quad_rule(S[m], [ti[m] for ti in tt], T[m], G, nodes)
                return out
        return self._u_quad_rule(s, t, tau, self.qG, None)

    def _u_quad_rule(self, s, t, tau, G, nodes):
        """:meth:`_u_quad` with one rule (weights G, nodes; None: the full rule)."""
        n = self.n
        if self.real_rot:
            kl = self.kl
            single = [i for i in range(n) if all(i not in (a, c) for a, c, _ in self.blocks)]
            gam = sum((kl[i] * t[i] for i in single), 0.0)
            ab = [(kl[a] * t[a] + kl[c] * t[c], kl[a] * t[c] - kl[c] * t[a], om)
                  for a, c, om in self.blocks]

            def kval(sh):
                val = gam
                for al, be, om in ab:
                    val = val + np.cos(om * sh) * al + np.sin(om * sh) * be
                return val
        else:
            # Re Σ_i c_i e^{k_i ŝ}, k = −iω, c_i = (K·left)_i t_i: the modes of a real Ã come
            # in conjugate pairs with conjugate c (one of each pair, twice), and
            # Re(c e^{(a+ib)ŝ}) = e^{aŝ}(Re c·cos bŝ − Im c·sin bŝ) in real arithmetic
            terms = []
            for i, fac in self._mode_pairs:
                c = fac * (self.kl[i] * t[i])
                k = complex(-1j * self.om[i])
                terms.append((np.real(c), np.imag(c), k.real, k.imag))

            def kval(sh):
                val = 0.0
                # e^{aŝ} = 1 to below UNIT_EXP_TOL when |aŝ| is: not evaluated
                big = float(np.max(np.abs(sh))) if np.size(sh) else 0.0
                for cr, ci, a, b in terms:
                    ph = b * sh
                    v = cr * np.cos(ph) - ci * np.sin(ph)
                    val = val + (v if a == 0.0 or abs(a) * big <= UNIT_EXP_TOL
                                 else np.exp(a * sh) * v)
                return val

        return self.flow.quad.integrate(tau, s, None, G, kval, nodes)

    def M1_minus_I(self, flow: Flow, deltas: np.ndarray, hhat: float) -> np.ndarray:
        """E(δ) = M_{δĥ}(1) − I per δ row (original coordinates): the direct formula on the
        direct rows, the quadrature one (no cancellation) on the others."""
        n, V, Vinv = self.n, self.V, self.Vinv
        Fd = np.einsum("ij,djk,kl->dil", V, self.Fc, Vinv)
        bd = self.bc @ V.T
        wd = self.wc @ Vinv
        Q1 = np.stack([flow.Q(n * d * hhat, 1.0) for d in deltas])
        E = Fd + np.einsum("di,dj,djk->dik", bd, wd, Q1) - np.eye(n)[None]
        rows = np.flatnonzero(self.quad)
        if rows.size:
            # K̃_h(1) in eigen-coordinates (u = K̃ z for y = V z, argument r = 1: s = 0)
            zero = np.zeros((rows.size, 1))
            tau = self.tau_delta[rows]
            Kt = np.stack([
                self._u_quad(zero, [zero + self.right[a, i] for a in range(n)], tau)[:, 0]
                for i in range(n)
            ], axis=1)  # (Dq, n)
            Ec = self.Eq[rows] + np.einsum("di,dj->dij", self.bq[rows], Kt)
            E[rows] = np.einsum("ij,djk,kl->dil", V, Ec, Vinv)
        return E

    # -- ‖y‖_d: the shared Newton iteration of Dilation.lognorm_coords
    def lognorm(self, C, s_guess, active):
        """s = ln‖y‖_d and Z = d(−s)y (eigen-coordinates) of every active state.

        ``C``: the n eigen-coordinate arrays (D, N) of the states; ``s_guess`` (D, N) a
        warm start (non-finite: none). Returns (s, Z, zero, bad): zero = the state is the
        origin (or below e^{−650}; s = −inf, Z = 0), bad = not finite or above e^{650}
        (diverged)."""
        n = self.n
        C = np.asarray(C)
        shape = C.shape[1:]
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.abs(C).max(axis=0)
            lm = np.log(m)
            bad = active & ~(lm <= _LOG_HUGE)  # also NaN
            zero = active & ~bad & (lm < _LOG_ZERO)
            live = active & ~bad & ~zero
        Cf, mf, lmf = C.reshape(n, -1), m.reshape(-1), lm.reshape(-1)
        gf = np.asarray(s_guess, dtype=float).reshape(-1)
        if bool(np.all(live)):
            s, Z = self.dil.lognorm_coords(Cf / mf, lmf, gf)
            return s.reshape(shape), Z.reshape(C.shape), zero, bad
        idx = np.flatnonzero(live)
        s = np.full(mf.size, -np.inf)
        Z = np.zeros_like(Cf)
        if idx.size:
            s[idx], Z[:, idx] = self.dil.lognorm_coords(Cf[:, idx] / mf[idx], lmf[idx], gf[idx])
        return s.reshape(shape), Z.reshape(C.shape), zero, bad

    def chunk(self, sl: slice) -> _Kernel:
        """A view of the kernel restricted to the δ rows ``sl``."""
        k = copy.copy(self)
        k.Fc, k.bc, k.wc, k.lndelta = self.Fc[sl], self.bc[sl], self.wc[sl], self.lndelta[sl]
        k.quad, k.Eq, k.bq = self.quad[sl], self.Eq[sl], self.bq[sl]
        k.tau_delta = self.tau_delta[sl]
        return k

    # -- u = w_δ · Q_{nδĥ}(‖y‖_d) y, from s = ln‖y‖_d and Z = d(−s)y (Corollary 1)
    def control(self, s, Z, live):
        mu, rho, n = self.mu, self.rho, self.n
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            sh, alive = self.flow.shat_log(mu * s + self.lndelta)  # ln δ_eff = ln(δ r^μ)
            alive &= live
            sigma = np.where(alive, s - rho * sh, 0.0)
            # t = right · z, rotated, r = left · t  (expm(Ãŝ) z)
            t = [sum(self.right[i, j] * Z[j] for j in range(n)) for i in range(n)]
            if self.real_rot:
                for i, j, om in self.blocks:
                    c, sn = np.cos(om * sh), np.sin(om * sh)
                    t[i], t[j] = c * t[i] + sn * t[j], c * t[j] - sn * t[i]
            else:
                t = [t[i] * np.exp(-1j * self.om[i] * sh) for i in range(n)]
            # u = Σ_i w_i e^{λ_i σ} r_i
            u = 0.0
            for i in range(n):
                ri = sum(self.left[i, j] * t[j] for j in range(n))
                if not self.real_rot:
                    ri = ri.real
                u = u + (self.wc[:, i : i + 1] * np.exp(self.lam[i] * sigma)) * ri
        return np.where(alive, u, 0.0)

    def advance(self, C, s, Z, live):
        """One step y ← M_{δĥ}(‖y‖_d) y of every live state (eigen-coordinates): the direct
        formula F_δ y + b_δ (w_δ·Q y), or where the switching rule of the closed-loop
        quadrature selects the state (δ_eff ≤ delta_switch) y + (A_h − I)y + B_h ũ."""
        n = self.n
        use_q = None
        if self.delta_switch > 0:
            with np.errstate(over="ignore", invalid="ignore"):
                use_q = live & (self.mu * s + self.lndelta <= math.log(self.delta_switch))
            if not use_q.any():
                use_q = None
        all_q = use_q is not None and bool(np.all(use_q | ~live))
        out_d = None
        if not all_q:
            with np.errstate(over="ignore", invalid="ignore"):
                out_d = self.step(C, self.control(s, Z, live))
            if use_q is None or not np.any(use_q):
                return out_d
        if out_d is None:  # every live state: no gather
            t = [sum(self.right[i, j] * Z[j] for j in range(n)) for i in range(n)]
            uq = np.where(use_q, self._u_quad(s, t, self.tau_delta), 0.0)
        else:  # only the states the rule selects (the others keep the direct formula)
            Zq = [Zj[use_q] for Zj in Z]
            t = [sum(self.right[i, j] * Zq[j] for j in range(n)) for i in range(n)]
            uq = np.zeros(np.shape(s))
            uq[use_q] = self._u_quad(s[use_q], t,
                                     np.broadcast_to(self.tau_delta, np.shape(s))[use_q])
        out_q = []
        for i in range(n):
            acc = C[i] + self.bq[:, i : i + 1] * uq
            for j in range(n):
                acc = acc + self.Eq[:, i, j : j + 1] * C[j]
            out_q.append(acc)
        if out_d is None:
            return out_q
        return [np.where(use_q, out_q[i], out_d[i]) for i in range(n)]

    def step(self, C, u):
        """c ← F_δ c + b_δ u."""
        n = self.n
        out = []
        for i in range(n):
            acc = self.bc[:, i : i + 1] * u
            for j in range(n):
                acc = acc + self.Fc[:, i, j : j + 1] * C[j]
            out.append(acc)
        return out


def _trajectories(ker: _Kernel, c0: np.ndarray, cw: np.ndarray | None, k_max: int,
                  keep_all: bool = False, with_arg: bool = False):
    """Iterate Θ_k for the δ rows of ``ker``: samples c0 (N, n) for every row plus one
    extra sample per row cw (D, n) (if given). Returns (worst (k_max, D), diverged
    (k_max, D)), and with ``keep_all`` every value (k_max, D, N[+1]) as a third item; with
    ``with_arg`` instead the sample index of each row's worst value (k_max, D)."""
    n = ker.n
    D = ker.Fc.shape[0]
    if cw is None:
        N = c0.shape[0]
        C = [np.ascontiguousarray(np.broadcast_to(c0[:, i], (D, N))) for i in range(n)]
    else:
        N = c0.shape[0] + 1
        C = [np.concatenate([np.broadcast_to(c0[:, i], (D, N - 1)), cw[:, i : i + 1]], axis=1)
             for i in range(n)]
    allv = np.zeros((k_max, D, N)) if keep_all else None
    dead = np.zeros((D, N), dtype=bool)  # reached the origin
    div = np.zeros((D, N), dtype=bool)  # diverged (left the float range / NaN)
    worst = np.zeros((k_max, D))
    ndiv = np.zeros((k_max, D), dtype=int)
    arg = np.zeros((k_max, D), dtype=int)
    s, Z, zero, bad = ker.lognorm(C, np.zeros((D, N)), np.ones((D, N), dtype=bool))
    s_prev = s
    for k in range(1, k_max + 1):
        dead |= zero
        div |= bad
        live = ~(dead | div)
        C = ker.advance(C, s, Z, live)
        if not np.all(live):
            C = [np.where(live, c, 0.0) for c in C]
        with np.errstate(invalid="ignore"):
            guess = 2.0 * s - s_prev  # linear extrapolation of ln‖y_k‖_d
        s_prev = s
        s, Z, zero, bad = ker.lognorm(C, guess, live)
        dead |= zero
        div |= bad
        with np.errstate(over="ignore"):
            val = np.exp(np.minimum(s, _C.EXP_SUM_MAX))
        val = np.where(dead, 0.0, val)
        val = np.where(div | np.isnan(val), np.inf, val)
        worst[k - 1] = np.max(val, axis=1)
        if with_arg:
            arg[k - 1] = np.argmax(val, axis=1)
        ndiv[k - 1] = np.sum(div, axis=1)
        if keep_all:
            allv[k - 1] = val
    if keep_all:
        return worst, ndiv, allv
    return (worst, ndiv, arg) if with_arg else (worst, ndiv)


def _real_rotation(design):
    """expm(Ãφ) = left · R(φ) · right with R(φ) real block-diagonal rotations
    (Ã X-skew: S = X^{−1/2}ÃX^{1/2} skew, real Schur S = U T Uᵀ). Returns
    (left, right, blocks [(i, i+1, ω)]) or None if T is not in the expected form."""
    from scipy.linalg import schur

    from ..core.linalg import spd_sqrt

    Xh, Xmh = spd_sqrt(design.X)
    S = Xmh @ design.Atilde @ Xh
    Sk = 0.5 * (S - S.T)
    T, U = schur(Sk, output="real")
    n = T.shape[0]
    scale = max(np.abs(T).max(), _C.SCALE_FLOOR)
    blocks = []
    i = 0
    while i < n:
        if i + 1 < n and abs(T[i + 1, i]) > _C.ROUNDOFF_RTOL * scale:
            b = T[i, i + 1]
            diag = abs(T[i, i]) + abs(T[i + 1, i + 1])
            if abs(T[i + 1, i] + b) > _C.REL_SLACK * scale or diag > _C.REL_SLACK * scale:
                return None
            # expm([[0, b], [−b, 0]]φ) = [[cos bφ, sin bφ], [−sin bφ, cos bφ]]
            blocks.append((i, i + 1, float(b)))
            i += 2
        else:
            if abs(T[i, i]) > _C.REL_SLACK * scale:
                return None
            i += 1
    return Xh @ U, U.T @ Xmh, blocks


