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

from ..flow import Flow
from ..sampling import Sampler
from .radii import opnorms

#: rows where eps·κ(δ) of the direct formula exceeds this use the quadrature form of ũ_h
QUAD_SWITCH = 1e-12
#: largest δ_eff = δ‖y‖_d^μ at which the quadrature form is used
QUAD_DELTA_MAX = 0.2
#: most Gauss–Legendre nodes of the quadrature form (chosen per design, see _Kernel)
QUAD_NODES_MAX = 16
#: a Newton step (of ln‖y‖_d) smaller than this ends the iteration (see _Kernel._newton)
NEWTON_ACCEPT = 3e-9
#: states with max |coordinate| below e^{_LOG_ZERO} are treated as the origin
_LOG_ZERO = -650.0
#: states with max |coordinate| above e^{_LOG_HUGE} are treated as diverged
_LOG_HUGE = 650.0
#: number of states (δ rows × samples) iterated together (keeps arrays cache-sized)
CHUNK_STATES = 1 << 15


class _Kernel:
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
        H = V.T @ dil.P @ V
        Hp = V.T @ dil.PG @ V
        # products z_i z_j (i ≤ j) with their weights in f = zᵀHz and g = zᵀ(HΛ+ΛH)z
        self.pairs = [
            (i, j, (1.0 if i == j else 2.0) * H[i, j], (1.0 if i == j else 2.0) * Hp[i, j])
            for i in range(n)
            for j in range(i, n)
        ]
        hhat = 1.0 / (abs(self.mu) * self.rho * n)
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
        self.alpha, self.beta = dil.alpha, dil.beta
        hw = np.linalg.eigvalsh(H)
        self.lnp_lo = 0.5 * math.log(hw[0])  # m²·λ_min(H) ≤ cᵀHc ≤ m²·n·λ_max(H)
        self.lnp_hi = 0.5 * math.log(n * hw[-1])
        # unit P-norm state used as a placeholder for states outside the fast path
        e = np.zeros(n)
        e[0] = 1.0
        e /= math.sqrt(e @ dil.P @ e)
        self.placeholder = Vinv @ e
        # cancellation factor of the direct formula F_δ y + L_δ Q y, per δ row
        Fd = np.einsum("ij,djk,kl->dil", V, self.Fc, Vinv)
        Ld = np.einsum("di,dj->dij", self.bc @ V.T, self.wc @ Vinv)
        self.kappa_direct = opnorms(dil, Fd) + opnorms(dil, Ld)
        self._setup_quadrature(design, deltas * hhat, hhat)

    # -- the cancellation-free form of ũ_h for small steps
    def _setup_quadrature(self, design, steps: np.ndarray, hhat: float):
        """ũ_h(y) = e_nᵀW_h⁻¹(Q_{nh}(r) − A_hⁿ)y is, by variation of constants and the
        identities d_*(−ln h)e^{τA} = e^{(τ/h)A}d_*(−ln h), d_*(−ln h)B = B/h of Lemma
        Lemma 5 (W_h = d_*(ln h)W_1),

            ũ_h(y) = ∫_0^n g(σ) u(x(hσ)) dσ,   g(σ) = e_nᵀ W_1⁻¹ e^{(n−σ)A} B,

        with u(x(t)) = r(t)^{1+μ} K e^{Ãŝ(t)} p along the exact closed loop from y
        (Corollary 1: r(t) = e^{ln r − ρŝ(t)} = ‖x(t)‖_d, p = d(−ln r)y and
        d(−ln r(t))x(t) = e^{Ãŝ(t)}p; K0 = 0 under Assumption 1). Gauss–Legendre on [0, n]
        is accurate to rounding when the step is small relative to the state,
        δ_eff = δ‖y‖_d^μ ≤ QUAD_DELTA_MAX (the integrand is analytic, its nearest
        singularity at σ = n/δ_eff), exactly where the direct formula loses
        ≈ log10 κ(δ) ~ (n−1)·log10(1/δ) digits. Used on the rows where eps·κ(δ) >
        QUAD_SWITCH; the state update there is y + (A_h − I)y + B_h ũ, with
        A_h − I = A·hφ₁(hA), B_h = hφ₁(hA)B (no cancellation)."""
        from numpy.polynomial.legendre import leggauss
        from scipy.linalg import expm

        from ..sampling import controllability_Wh, zoh

        n, V, Vinv = self.n, self.V, self.Vinv
        D = steps.size
        A = np.asarray(design.A, dtype=float)
        b = np.asarray(design.B, dtype=float)[:, 0]
        eps = np.finfo(float).eps
        K0_ok = float(np.linalg.norm(design.K0)) <= 1e-13 * (1.0 + np.linalg.norm(design.K))
        omax = float(np.max(np.abs(self.om))) if not self.real_rot else max(
            [abs(o) for _, _, o in self.blocks], default=0.0)
        # total rotation phase over the interval ≈ ω_max·nh_eff = ω_max·δ_eff/(|μ|ρ) ≤ 2
        self.delta_q_max = QUAD_DELTA_MAX
        if omax > 0:
            self.delta_q_max = min(QUAD_DELTA_MAX, 2.0 * abs(self.mu) * self.rho / omax)
        deltas = steps / hhat
        self.quad = (eps * self.kappa_direct > QUAD_SWITCH) & (deltas <= self.delta_q_max)
        if not K0_ok:
            self.quad[:] = False
        self.Eq = np.zeros((D, n, n))  # eigen-coordinates of A_h − I
        self.bq = np.zeros((D, n))  # eigen-coordinates of B_h
        if not np.any(self.quad):
            return
        # nodes: Gauss–Legendre error ~ max(ϱ^{−2q}, (φ/4)^{2q}/(2q)!) with ϱ ≈ 4/δ_q the
        # Bernstein ellipse through the singularity σ = n/δ_q and φ the rotation phase over
        # the interval; δ_q = twice the largest quadrature δ (states drifting beyond it
        # use the direct formula, accurate there)
        self.delta_q = min(self.delta_q_max, 2.0 * float(np.max(deltas[self.quad])))
        phase = omax * self.delta_q / (abs(self.mu) * self.rho)
        q = max(4, (n + 1) // 2 + 2)
        while q < QUAD_NODES_MAX and max(
            (4.0 / self.delta_q) ** (-2 * q),
            (phase / 4.0) ** (2 * q) / math.factorial(2 * q),
        ) > 1e-18:
            q += 1
        self.quad_nodes = q
        x, w = leggauss(q)
        self.qsig = 0.5 * n * (x + 1.0)  # nodes on [0, n]
        A1, B1 = zoh(A, b[:, None], 1.0)
        W1 = controllability_Wh(A1, B1)
        en_W1inv = np.linalg.solve(W1.T, np.eye(n)[-1])
        g = np.array([en_W1inv @ expm((n - sj) * A) @ b for sj in self.qsig])
        self.qG = 0.5 * n * w * g  # weights of ∫_0^n g(σ)·(·) dσ
        self.kl = (np.asarray(design.K, dtype=float)[0] @ V) @ self.left  # K V · left
        rows = np.flatnonzero(self.quad)
        hs = steps[rows]
        # h φ₁(hA) = Σ_k h^{k+1} A^k/(k+1)! (a finite sum for nilpotent A; the series is
        # exact for any A and converges fast for the small h of these rows)
        nA = float(np.linalg.norm(A, 2))
        hphi = np.zeros((rows.size, n, n))
        Ak = np.eye(n)
        coef = hs.copy()
        for k in range(200):
            hphi += coef[:, None, None] * Ak[None]
            Ak = Ak @ A
            coef = coef * hs / (k + 2)
            if float(np.max(coef)) * nA ** (k + 1) <= 1e-18 * float(np.min(hs)):
                break
        self.Eq[rows] = np.einsum("ij,jk,dkl,lm->dim", Vinv, A, hphi, V)
        self.bq[rows] = np.einsum("ij,djk,k->di", Vinv, hphi, b)

    def _u_quad(self, s, t, lndelta):
        """ũ for states with s = ln‖y‖_d, t = right·z (z = d(−s)y, eigen-coordinates)."""
        mu, rho, n = self.mu, self.rho, self.n
        sg = 1.0 if mu > 0 else -1.0
        with np.errstate(over="ignore", invalid="ignore", under="ignore", divide="ignore"):
            deff = np.exp(mu * s + lndelta)  # δ_eff = δ r^μ
            base = np.exp((1.0 + mu) * s)
            if self.real_rot:
                kl = self.kl
                single = [i for i in range(n)
                          if all(i not in (a, c) for a, c, _ in self.blocks)]
                gam = sum((kl[i] * t[i] for i in single), 0.0)
                ab = [(kl[a] * t[a] + kl[c] * t[c], kl[a] * t[c] - kl[c] * t[a], om)
                      for a, c, om in self.blocks]
            else:
                at = [self.kl[i] * t[i] for i in range(n)]
            u = 0.0
            for sj, Gj in zip(self.qsig, self.qG, strict=True):
                lg = np.log1p(sg * deff * (sj / n))
                sh = lg / (rho * mu)
                wgt = Gj * base * np.exp(-(1.0 + mu) / mu * lg)
                if self.real_rot:
                    val = gam
                    for al, be, om in ab:
                        val = val + np.cos(om * sh) * al + np.sin(om * sh) * be
                else:
                    val = sum((at[i] * np.exp(-1j * self.om[i] * sh) for i in range(n)), 0.0)
                    val = val.real
                u = u + wgt * val
        return u, deff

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
            lnd = np.log(deltas[rows])[:, None]
            Kt = np.stack([
                self._u_quad(zero, [zero + self.right[a, i] for a in range(n)], lnd)[0][:, 0]
                for i in range(n)
            ], axis=1)  # (Dq, n)
            Ec = self.Eq[rows] + np.einsum("di,dj->dij", self.bq[rows], Kt)
            E[rows] = np.einsum("ij,djk,kl->dil", V, Ec, Vinv)
        return E

    # -- ‖y‖_d: safeguarded Newton on ln f(s), f(s) = ‖d(−s)y‖² (as Dilation.lognorm)
    def _fg(self, Z):
        f = g = 0.0
        for i, j, hij, hpij in self.pairs:
            zz = Z[i] * Z[j]
            f = f + hij * zz
            g = g + hpij * zz
        return f, g

    def _newton(self, C, lm, s, maxiter: int, tol: float, compact_below: float = 0.05):
        """Newton iterations for the state e^{lm}·C from the guess s (finite, same shape
        as the C[i]).

        Returns (s, converged). Arrays may be of any shape; once fewer than
        ``compact_below`` of the entries are still moving, the rest continue on a
        compacted copy."""
        lam = self.lam
        lo = np.full(s.shape, -np.inf)
        hi = np.full(s.shape, np.inf)
        done = np.zeros(s.shape, dtype=bool)
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for it in range(maxiter):
                Z = [C[i] * np.exp(lm - lam[i] * s) for i in range(self.n)]
                f, g = self._fg(Z)
                lf = np.log(f)
                lo = np.where(lf > 0, s, lo)
                hi = np.where(lf < 0, s, hi)
                s_new = s + lf * f / g
                out = ~((s_new >= lo) & (s_new <= hi))
                # a Newton step below NEWTON_ACCEPT is final: the next error is ≤
                # (α²/β)·step² (quadratic convergence of Newton on ln f), below rounding
                step = np.abs(s_new - s)
                done = step <= NEWTON_ACCEPT * (1.0 + np.abs(s))
                if np.any(out):
                    s_new = np.where(out, 0.5 * (lo + hi), s_new)
                    done &= ~out
                    done |= np.abs(s_new - s) <= tol * (1.0 + np.abs(s))
                s = s_new
                nleft = s.size - int(np.count_nonzero(done))
                if nleft == 0:
                    break
                if nleft < compact_below * s.size:
                    # finish the few stragglers on a compacted copy
                    shape = s.shape
                    idx = np.flatnonzero(~done)
                    sub_s, sub_ok = self._newton(
                        [c.reshape(-1)[idx] for c in C], lm.reshape(-1)[idx], s.reshape(-1)[idx],
                        maxiter - it - 1, tol, compact_below=0.0,
                    )
                    s, done = s.reshape(-1).copy(), done.reshape(-1).copy()
                    s[idx], done[idx] = sub_s, sub_ok
                    s, done = s.reshape(shape), done.reshape(shape)
                    break
        return s, done & np.isfinite(s)

    def lognorm(self, C, s_guess, active, maxiter: int = 40, tol: float = 1e-13):
        """s = ln‖y‖_d and Z = d(−s)y (eigen-coordinates) of every active state.

        Returns (s, Z, zero, bad): zero = the state is the origin (or below e^{−650};
        s = −inf, Z = 0), bad = not finite or above e^{650} (diverged). Newton runs on
        the state scaled by m = max|c_i| (z_i = (c_i/m)·e^{ln m − λ_i s}); states where it
        does not converge go through :meth:`Dilation.lognorm` (bisection-safeguarded)."""
        n = self.n
        with np.errstate(invalid="ignore", divide="ignore"):
            m = np.abs(C[0])
            for i in range(1, n):
                m = np.maximum(m, np.abs(C[i]))
            lm = np.log(m)
            bad = active & ~(lm <= _LOG_HUGE)  # also NaN
            zero = active & ~bad & (lm < _LOG_ZERO)
            live = active & ~bad & ~zero
        all_live = bool(np.all(live))
        if all_live:
            Cs = [c / m for c in C]
        else:
            m1 = np.where(live, m, 1.0)
            lm = np.where(live, lm, 0.0)
            Cs = [np.where(live, C[i] / m1, self.placeholder[i]) for i in range(n)]
        # crude bracket of the root from ln m (‖y‖² = cᵀHc ∈ [h_lo, h_hi]·m²)
        lp_lo, lp_hi = lm + self.lnp_lo, lm + self.lnp_hi
        lo = np.minimum(np.minimum(lp_lo / self.alpha, lp_lo / self.beta),
                        np.minimum(lp_hi / self.alpha, lp_hi / self.beta))
        hi = np.maximum(np.maximum(lp_lo / self.alpha, lp_lo / self.beta),
                        np.maximum(lp_hi / self.alpha, lp_hi / self.beta))
        s0 = np.where(np.isfinite(s_guess), s_guess, 0.5 * (lo + hi))
        s0 = np.minimum(np.maximum(s0, lo), hi)
        s, ok = self._newton(Cs, lm, s0, maxiter, tol)
        slow = live & ~ok
        s = s if all_live else np.where(live, s, -np.inf)
        if np.any(slow):
            idx = np.nonzero(slow)
            Yslow = np.stack([C[i][idx] for i in range(n)], axis=1) @ self.V.T
            s[idx] = self.dil.lognorm(Yslow)
        with np.errstate(over="ignore", invalid="ignore", under="ignore"):
            Z = [Cs[i] * np.exp(lm - self.lam[i] * s) for i in range(n)]
            if not all_live:
                Z = [np.where(live, z, 0.0) for z in Z]
        return s, Z, zero, bad

    def chunk(self, sl: slice) -> _Kernel:
        """A view of the kernel restricted to the δ rows ``sl``."""
        k = copy.copy(self)
        k.Fc, k.bc, k.wc, k.lndelta = self.Fc[sl], self.bc[sl], self.wc[sl], self.lndelta[sl]
        k.quad, k.Eq, k.bq = self.quad[sl], self.Eq[sl], self.bq[sl]
        return k

    # -- u = w_δ · Q_{nδĥ}(‖y‖_d) y, from s = ln‖y‖_d and Z = d(−s)y (Corollary 1)
    def control(self, s, Z, live):
        mu, rho, n = self.mu, self.rho, self.n
        with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
            a = mu * s + self.lndelta  # ln(|μ|ρτ r^μ)
            if mu > 0:
                alive = live
                lg = np.logaddexp(0.0, a)
            else:
                alive = live & (a < 0)
                lg = np.log(-np.expm1(np.minimum(a, -1e-300)))
            sh = np.where(alive, lg / (rho * mu), 0.0)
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
        formula F_δ y + b_δ (w_δ·Q y), or on the quadrature rows (while δ_eff ≤
        delta_q) y + (A_h − I)y + B_h ũ."""
        n = self.n
        use_q = None
        if np.any(self.quad):
            with np.errstate(over="ignore", invalid="ignore"):
                deff = np.exp(self.mu * s + self.lndelta)
            use_q = self.quad[:, None] & live & (deff <= self.delta_q)
        all_q = use_q is not None and bool(np.all(use_q | ~live))
        out_d = None
        if not all_q:
            with np.errstate(over="ignore", invalid="ignore"):
                out_d = self.step(C, self.control(s, Z, live))
            if use_q is None or not np.any(use_q):
                return out_d
        t = [sum(self.right[i, j] * Z[j] for j in range(n)) for i in range(n)]
        uq, _ = self._u_quad(s, t, self.lndelta)
        uq = np.where(use_q, uq, 0.0)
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
                  keep_all: bool = False):
    """Iterate Θ_k for the δ rows of ``ker``: samples c0 (N, n) for every row plus one
    extra sample per row cw (D, n) (if given). Returns (worst (k_max, D), diverged
    (k_max, D)), and with ``keep_all`` every value (k_max, D, N[+1]) as a third item."""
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
            val = np.exp(np.minimum(s, 700.0))
        val = np.where(dead, 0.0, val)
        val = np.where(div | np.isnan(val), np.inf, val)
        worst[k - 1] = np.max(val, axis=1)
        ndiv[k - 1] = np.sum(div, axis=1)
        if keep_all:
            allv[k - 1] = val
    return (worst, ndiv, allv) if keep_all else (worst, ndiv)

def _real_rotation(design):
    """expm(Ãφ) = left · R(φ) · right with R(φ) real block-diagonal rotations
    (Ã X-skew: S = X^{−1/2}ÃX^{1/2} skew, real Schur S = U T Uᵀ). Returns
    (left, right, blocks [(i, i+1, ω)]) or None if T is not in the expected form."""
    from scipy.linalg import schur

    from ..linalg import spd_sqrt

    Xh, Xmh = spd_sqrt(design.X)
    S = Xmh @ design.Atilde @ Xh
    Sk = 0.5 * (S - S.T)
    T, U = schur(Sk, output="real")
    n = T.shape[0]
    scale = max(np.abs(T).max(), 1e-300)
    blocks = []
    i = 0
    while i < n:
        if i + 1 < n and abs(T[i + 1, i]) > 1e-12 * scale:
            b = T[i, i + 1]
            diag = abs(T[i, i]) + abs(T[i + 1, i + 1])
            if abs(T[i + 1, i] + b) > 1e-9 * scale or diag > 1e-9 * scale:
                return None
            # expm([[0, b], [−b, 0]]φ) = [[cos bφ, sin bφ], [−sin bφ, cos bφ]]
            blocks.append((i, i + 1, float(b)))
            i += 2
        else:
            if abs(T[i, i]) > 1e-9 * scale:
                return None
            i += 1
    return Xh @ U, U.T @ Xmh, blocks


