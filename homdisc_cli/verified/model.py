"""Rigorous enclosures of the matrices of the consistent discretization (no I/O).

:class:`ArbModel` holds a design's data as exact balls (each stored double of K, P, A, B
is taken as the exact number it represents; G_d is the exact solution of the design
equations, not the stored float one, see ``Gd_deviation``) and encloses,
for a δ-interval [δ] (units of ĥ, sampling step h = δĥ):

- the direct form (the matrices L_h, F_h and M_h(1) of the closed loop):
  E(δ) = M_{δĥ}(1) − I = (A_h − I) + L_h (Q_{nh}(1) − A_hⁿ) and
  Δ(δ) = P − M_{δĥ}(1)ᵀ P M_{δĥ}(1) = −(EᵀP + PE + EᵀPE)   (Remark 3, with the
  misprint Mᵀ X⁻¹ Mᵀ read as Mᵀ X⁻¹ M);
- the cancellation-free scaled form, valid when the homogeneity identities hold exactly
  for the stored matrices (A nilpotent, G_d A − A G_d = −μA, G_d B = B, K0 = 0):

      E(δ) = h·G(h),  G(h) = A φ₁(hA) + φ₁(hA) B K̃_h(1),
      K̃_h(1) = e_nᵀW_h⁻¹(Q_{nh}(1) − A_hⁿ) = ∫₀ⁿ g(σ) k(hσ) dσ,
      g(σ) = e_nᵀ W_1⁻¹ e^{(n−σ)A} B,  k(t) = (1 + μρt)^{−1−1/μ} K e^{Ã ŝ(t)},

  (variation of constants for Q_t(1) = d(−ρŝ(t)) e^{Ãŝ(t)} of the closed-form flow, and
  W_h = d_*(ln h) W_1 of the appendix lemma), so that

      Δ(δ)/(δĥ) = D(δ) = −(GᵀP + PG) − h GᵀPG,   D(0) = ρ(PG_d + G_dᵀP) ≻ 0.

  K̃ is a power series in δ (radius of convergence 1): its coefficients are computed
  exactly (ball arithmetic) up to order M, the tail by a majorant series (see
  :meth:`ArbModel._setup_series`).
"""

from __future__ import annotations

import math

import numpy as np
from flint import arb, arb_mat

from . import arb as ab

#: the series form E = hG(h) is summed to the first order whose majorant tail at
#: series_delta is below SERIES_TOL, at most SERIES_ORDER_MAX terms
SERIES_TOL = 1e-30
SERIES_ORDER_MAX = 600


def columns_matrix(b: arb_mat, A: arb_mat, n: int) -> arb_mat:
    """[b, Ab, …, A^{n−1}b] for a column b (the controllability matrix of (A, b)).

    Parameters
    ----------
    b : arb_mat
        (n, 1) column.
    A : arb_mat
        (n, n) matrix.
    n : int
        Number of columns.

    Returns
    -------
    arb_mat
    """
    cols = [b]
    for _ in range(n - 1):
        cols.append(A * cols[-1])
    return arb_mat([[cols[j][i, 0] for j in range(n)] for i in range(n)])


class ArbModel:
    """Exact-ball data of one Assumption-1 design (use inside :func:`arb.precision`)."""

    def __init__(self, design, series_order: int | None = None, series_delta: float = 0.5,
                 series_tol: float = SERIES_TOL):
        n = design.n
        self.n = n
        self.mu_f, self.rho_f = float(design.mu), float(design.rho)
        self.mu, self.rho = arb(self.mu_f), arb(self.rho_f)
        self.sgn = 1 if self.mu_f > 0 else -1
        self.hhat = arb(1) / (abs(self.mu) * self.rho * n)  # ĥ = 1/(|μ|ρn)
        self.A = ab.mat(design.A)
        self.B = ab.mat(np.asarray(design.B, dtype=float).reshape(n, 1))
        # G_d = I + μ G0 with G0 the exact solution of the design equations (Theorem 3,
        # Y0 = 0) for the spec's A, B
        # (the stored G_d carries the round-off of a float solve); else the stored G_d
        G0q = ab.exact_G0(design.A, np.asarray(design.B, dtype=float).reshape(n, 1))
        self.Gd_source = "stored"
        if G0q is not None:
            Iq = ab.qmat(np.eye(n))
            Gdq = Iq + G0q * ab.q(self.mu_f)
            Aq, Bq = ab.qmat(design.A), ab.qmat(np.asarray(design.B, dtype=float).reshape(n, 1))
            self.Gd = ab.qmat_to_arb(Gdq)
            self.Gd_source = "exact"
            self.Gd_deviation = float(np.max(np.abs(np.asarray(design.Gd, dtype=float)
                                                    - np.array(Gdq.tolist(), dtype=float))))
            exact_comm = ab.q_is_zero(Gdq * Aq - Aq * Gdq + Aq * ab.q(self.mu_f))
            exact_b = ab.q_is_zero(Gdq * Bq - Bq)
        else:
            self.Gd = ab.mat(design.Gd)
            self.Gd_deviation = 0.0
        self.K = ab.mat(np.asarray(design.K, dtype=float).reshape(1, n))
        self.K0 = ab.mat(np.asarray(design.K0, dtype=float).reshape(1, n))
        self.P = ab.mat(0.5 * (np.asarray(design.P) + np.asarray(design.P).T))
        self.Pinv = self.P.inv()
        self.I = ab.eye(n)
        self.At = self.A + self.B * (self.K0 + self.K) + self.Gd * self.rho  # Ã
        Gd = np.asarray(design.Gd, dtype=float)
        if G0q is not None:
            Gd = np.array(Gdq.tolist(), dtype=float)
            self.gd_diag = all(Gdq[i, j] == 0 for i in range(n) for j in range(n) if i != j)
        else:
            self.gd_diag = bool(np.array_equal(Gd, np.diag(np.diag(Gd))))
        self.gd_eigs = [self.Gd[i, i] for i in range(n)] if self.gd_diag else None
        # A^j/j!, A^j/(j+1)! (A nilpotent: finite sums are exact when A^n = 0)
        Ap = [self.I]
        for _ in range(n):
            Ap.append(Ap[-1] * self.A)
        self.Apow = Ap
        self.A_nilpotent = ab.is_exact_zero(Ap[n])
        # the homogeneity identities, checked exactly
        if G0q is None:
            exact_comm = ab.is_exact_zero(self.Gd * self.A - self.A * self.Gd + self.A * self.mu)
            exact_b = ab.is_exact_zero(self.Gd * self.B - self.B)
        self.identities = {
            "A^n = 0": self.A_nilpotent,
            "G_d A - A G_d = -mu A": exact_comm,
            "G_d B = B": exact_b,
            "K0 = 0": ab.is_exact_zero(self.K0),
        }
        self.exact_homogeneity = all(self.identities.values())
        self._setup_bounds()
        self.series = None
        self.series_delta = float(series_delta)
        if self.exact_homogeneity and self.a is not None:
            M = series_order
            if M is None:  # smallest order whose majorant tail at series_delta is tiny
                gamma = self.a / (abs(self.mu) * self.rho) + abs(arb(-1) - arb(1) / self.mu)
                M = 20
                while M < SERIES_ORDER_MAX:
                    t = _majorant_tail(gamma, M, self.series_delta)
                    if t is not None and t < series_tol:
                        break
                    M += 20
            self._setup_series(int(M))

    # ------------------------------------------------------------ proven constants
    def _setup_bounds(self):
        n = self.n
        """β: G_dᵀP + PG_d ⪰ 2βP (so ‖d(s)‖_P ≤ e^{βs} for s ≤ 0, the monotone dilation);
        β̄: G_dᵀP + PG_d ⪯ 2β̄P;
        a ≥ ‖Ã‖_P; ε: ÃᵀP + PÃ ⪯ 2εP (‖e^{Ãt}‖_P ≤ e^{εt}, t ≥ 0). All proven."""
        P, Gd, At = self.P, self.Gd, self.At
        Pm = ab.mid(P)
        w, U = np.linalg.eigh(Pm)
        Ph, Pmh = (U * np.sqrt(w)) @ U.T, (U / np.sqrt(w)) @ U.T

        def rel_eigs(S):  # eigenvalues of P^{-1/2} S P^{-1/2}
            m = ab.mid(S)
            return np.linalg.eigvalsh(Pmh @ (0.5 * (m + m.T)) @ Pmh)

        Sg = Gd.transpose() * P + P * Gd
        b_est = 0.5 * float(rel_eigs(Sg)[0])
        self.beta = None
        for f in (*(1 - f for f in ab.SHRINK_LADDER), 0.9, 0.5):
            b = arb(b_est * f)
            if b_est > 0 and ab.is_pd(Sg - P * (2 * b)):
                self.beta = b
                break
        # β̄: PG_d + G_dᵀP ⪯ 2β̄P (with β: d/dt ln‖d(t)z‖_P ∈ [β, β̄], the homogeneous
        # norm of a ball vector, kstar.log_dnorm)
        b_up = 0.5 * float(rel_eigs(Sg)[-1])
        self.beta_up = None
        for add in ab.SLACK_LADDER:
            b = arb(b_up * (1 + add) + add)
            if ab.is_pd(P * (2 * b) - Sg):
                self.beta_up = b
                break
        Sa = At.transpose() * P + P * At
        e_est = 0.5 * float(rel_eigs(Sa)[-1])
        self.eps = None
        for add in ab.WIDE_SLACK_LADDER:
            e = arb(max(e_est, 0.0) + add)
            if ab.is_pd(P * (2 * e) - Sa):
                self.eps = e
                break
        c = ab.pnorm_sq_bound(At, P, float(np.linalg.norm(Ph @ ab.mid(At) @ Pmh, 2) ** 2))
        self.a = c.sqrt() if c is not None else None
        self.Ph_f, self.Pmh_f = Ph, Pmh
        self.T = ab.mat(Pmh)
        self.precond = False
        try:
            self.Tinv = self.T.inv()
            self.Phat = self.T.transpose() * P * self.T
            self.precond = True
            # ‖T‖₂² ≤ ‖T‖_F²: λ_min(S) ≥ λ_min(TᵀST)/‖T‖₂² for S ≻ 0
            self.T_norm2_sq = sum((self.T[i, j] ** 2 for i in range(n) for j in range(n)),
                                  arb(0))
        except (ZeroDivisionError, ValueError):
            pass

    # ------------------------------------------------------------ basic pieces
    def dil(self, s: arb) -> arb_mat:
        """d(s) = e^{s G_d} (exact diagonal for a diagonal G_d).

        Parameters
        ----------
        s : arb
            The dilation exponent.

        Returns
        -------
        arb_mat
        """
        n = self.n
        if self.gd_diag:
            out = arb_mat(n, n)
            for i in range(n):
                out[i, i] = (s * self.gd_eigs[i]).exp()
            return out
        return (self.Gd * s).exp()

    def zoh(self, h: arb):
        """(A_h − I, A_h, B_h, φ₁(hA)): A_h = e^{hA}, B_h = hφ₁(hA)B (finite sums, A
        nilpotent).

        Parameters
        ----------
        h : arb
            The sampling period (a ball).

        Returns
        -------
        tuple of arb_mat
        """
        n = self.n
        Ah = ab.zeros(n, n)
        phi = ab.zeros(n, n)
        hk = arb(1)
        fact = 1
        for j in range(n):
            Ah += self.Apow[j] * (hk / fact)
            phi += self.Apow[j] * (hk / (fact * (j + 1)))
            hk *= h
            fact *= j + 1
        Ah_m_I = self.A * phi * h
        return Ah_m_I, Ah, phi * self.B * h, phi

    def wh(self, h: arb):
        """(A_h − I, A_h, B_h, W_h) with W_h = [B_h, A_hB_h, …, A_h^{n−1}B_h] (equation (20)):
        the one place the ball-arithmetic W_h is built (the float one: core.sampled).

        Parameters
        ----------
        h : arb
            The sampling period (a ball).

        Returns
        -------
        tuple of arb_mat
        """
        Ah_m_I, Ah, Bh, _ = self.zoh(h)
        return Ah_m_I, Ah, Bh, columns_matrix(Bh, Ah, self.n)

    def Q1(self, delta: arb, lo: float, hi: float) -> arb_mat:
        """Q_{nh}(1) of the closed-form flow (Corollary 1) for h = δĥ, δ ∈ [lo, hi]:
        d(−ρŝ) e^{Ãŝ}, ŝ = ln(1 + sgn(μ)δ)/(ρμ) (|μ|ρnĥ = 1); Q = 0 where 1 − δ ≤ 0
        (μ < 0: the origin is reached). Where ŝ is unbounded or wide (μ < 0, δ → 1) the
        enclosure is the P-norm ball ‖Q‖_P ≤ e^{−(ρβ − ε) ŝ(lo)}.

        Parameters
        ----------
        delta : arb
            The ball [lo, hi] of δ.
        lo, hi : float
            The δ range [lo, hi] (units of ĥ).

        Returns
        -------
        arb_mat or None
            None when no enclosure is available (the bounds β, ε are not proven).
        """
        n = self.n
        if self.sgn > 0:
            sh = (arb(1) + delta).log() / (self.rho * self.mu)
            return self.dil(-self.rho * sh) * (self.At * sh).exp()
        if lo >= 1.0:
            return ab.zeros(n, n)
        sh_lo = (arb(1) - arb(lo)).log() / (self.rho * self.mu)
        wide = hi >= 1.0
        if not wide:
            sh = (arb(1) - delta).log() / (self.rho * self.mu)
            wide = self.a is None or ab.upper((sh.rad() * 2) * self.a) > 0.5
        if wide:
            if self.beta is None or self.eps is None:
                return None
            rate = self.rho * self.beta - self.eps
            if not rate > 0:
                return None
            c = (-(rate * sh_lo)).exp()
            return ab.entry_bound_from_pnorm(c, self.P, self.Pinv)
        return self.dil(-self.rho * sh) * (self.At * sh).exp()

    def E_direct(self, lo: float, hi: float) -> arb_mat | None:
        """Enclosure of E(δ) = M_{δĥ}(1) − I for δ ∈ [lo, hi] (lo > 0), direct form.

        Parameters
        ----------
        lo, hi : float
            The δ range [lo, hi] (units of ĥ).

        Returns
        -------
        arb_mat or None
            None when W_h is not proven invertible or Q has no enclosure.
        """
        n = self.n
        delta = ab.interval(lo, hi)
        h = delta * self.hhat
        Ah_m_I, Ah, Bh, Wh = self.wh(h)
        try:
            Winv = Wh.inv()
        except (ZeroDivisionError, ValueError):
            return None
        wn = arb_mat([[Winv[n - 1, j] for j in range(n)]])
        Q = self.Q1(delta, lo, hi)
        if Q is None:
            return None
        Ahn = self.Apow_h(Ah)
        return Ah_m_I + Bh * (wn * (Q - Ahn))

    def Apow_h(self, Ah):
        """A_hⁿ.

        Parameters
        ----------
        Ah : arb_mat
            The enclosure of A_h.

        Returns
        -------
        arb_mat
        """
        out = self.I
        for _ in range(self.n):
            out = out * Ah
        return out

    def Delta_from_E(self, E: arb_mat, precond: bool = False) -> arb_mat:
        """Δ = −(PE + EᵀP + EᵀPE) = P − MᵀPM for M = I + E (the k = 1 test matrix).

        Parameters
        ----------
        E : arb_mat
            An enclosure of E(δ).
        precond : bool, optional
            Enclose TᵀXT instead (T ≈ P^{-1/2}, see :meth:`Delta_direct`).

        Returns
        -------
        arb_mat
        """
        if precond and self.precond:
            E = self.Tinv * E * self.T
            P = self.Phat
        else:
            P = self.P
        PE = P * E
        return -(PE.transpose() + PE + E.transpose() * PE)

    def Delta_direct(self, lo: float, hi: float, precond: bool = False) -> arb_mat | None:
        """Enclosure of Δ(δ), δ ∈ [lo, hi]; with ``precond`` of TᵀΔ(δ)T for the fixed
        invertible T ≈ P^{-1/2} (exact doubles): TᵀΔT ≻ 0 ⟺ Δ ≻ 0, and in these
        coordinates P̂ = TᵀPT ≈ I, so the enclosure is not dominated by the large
        eigenvalues of an ill-conditioned Δ.

        Parameters
        ----------
        lo, hi : float
            The δ range [lo, hi] (units of ĥ).
        precond : bool, optional
            Enclose TᵀXT instead (T ≈ P^{-1/2}, see :meth:`Delta_direct`).

        Returns
        -------
        arb_mat or None
        """
        E = self.E_direct(lo, hi)
        if E is None or not ab.finite(E):
            return None
        return ab.sym(self.Delta_from_E(E, precond))

    # ------------------------------------------------------------ scaled series form
    def _setup_series(self, M: int):
        """Coefficients of K̃_h(1) = Σ_m κ_m δ^m (h = δĥ) up to order M and the majorant
        constants of the tail.

        k(t) = c(t) K Y(t), c(t) = (1 + μρt)^p (p = −1 − 1/μ), Y(t) = e^{Ãŝ(t)} solves
        Y' = ŝ'(t) Ã Y with ŝ'(t) = 1/(1 + μρt): (m+1) Y_{m+1} = Ã Σ_j (−μρ)^j Y_{m−j}.
        μ_m = ∫₀ⁿ g(σ) σ^m dσ = Σ_j c_j n^{j+m+1} m!/(j+m+1)!, c_j = e_nᵀW_1⁻¹A^jB.
        κ_m = ĥ^m μ_m k_m. Tail (m > M), entry j: |κ_m e_j| ≤ C_j (γ)_m/m! δ^m/(m+1) with
        C_j = g_abs·n·√(K P⁻¹ Kᵀ)·√(P_jj), g_abs ≥ max|g| = Σ_j |c_j| n^j/j!,
        γ = a/(|μ|ρ) + |p|: Y is majorized (in the P-norm) by (1 − u)^{−a/(|μ|ρ)} and c by
        (1 − u)^{−|p|}, u = |μρ|t ≤ δσ/n ≤ δ."""
        if self.a is None:
            return
        n, mu, rho = self.n, self.mu, self.rho
        # W_1 and c_j
        _, A1, B1, W1 = self.wh(arb(1))
        W1inv = W1.inv()
        en = arb_mat([[W1inv[n - 1, j] for j in range(n)]])
        c = [(en * self.Apow[j] * self.B)[0, 0] for j in range(n)]
        fac = [arb(math.factorial(k)) for k in range(M + n + 3)]

        def moment(m):
            return sum((c[j] * arb(n) ** (j + m + 1) * fac[m] / fac[j + m + 1]
                        for j in range(n)), arb(0))

        mr = mu * rho
        Y = [self.I]
        for m in range(M):
            acc = ab.zeros(n, n)
            for j in range(m + 1):
                acc += Y[m - j] * ((-mr) ** j)
            Y.append(self.At * acc * (arb(1) / (m + 1)))
        p = arb(-1) - arb(1) / mu
        cc = [arb(1)]
        for m in range(1, M + 1):
            cc.append(cc[-1] * (p - (m - 1)) / m * mr)
        kap = []
        hh = arb(1)
        for m in range(M + 1):
            acc = ab.zeros(n, n)
            for i in range(m + 1):
                acc += Y[m - i] * cc[i]
            kap.append(self.K * acc * (moment(m) * hh))
            hh *= self.hhat
        g_abs = sum((abs(c[j]) * arb(n) ** j / fac[j] for j in range(n)), arb(0))
        kdual = (self.K * self.Pinv * self.K.transpose())[0, 0].sqrt()
        Cj = [g_abs * n * kdual * self.P[j, j].sqrt() for j in range(n)]
        gamma = self.a / (abs(mu) * rho) + abs(p)
        self.series = {"M": M, "kappa": kap, "C": Cj, "gamma": gamma, "mu0": moment(0)}

    def series_tail(self, dhi: float) -> arb | None:
        """Upper bound of Σ_{m>M} (γ)_m/m! δ^m/(m+1) for 0 ≤ δ ≤ dhi, or None.

        Parameters
        ----------
        dhi : float
            Right end of the δ range.

        Returns
        -------
        arb or None
        """
        s = self.series
        return _majorant_tail(s["gamma"], s["M"], dhi)

    def Ktilde_series(self, lo: float, hi: float) -> arb_mat | None:
        """Enclosure of K̃_{δĥ}(1) for δ ∈ [lo, hi] from the series (centred form of the
        polynomial part plus the proven tail).

        Parameters
        ----------
        lo, hi : float
            The δ range [lo, hi] (units of ĥ).

        Returns
        -------
        arb_mat or None
            (1, n); None when the tail bound does not converge on [0, hi].
        """
        s = self.series
        tail = self.series_tail(hi)
        if tail is None:
            return None
        kap = s["kappa"]
        # centered (mean-value) form of the polynomial part: p(c) + p'([δ])·[−r, r]
        c = 0.5 * (lo + hi)
        cb = arb(c)
        acc = kap[-1]
        for m in range(len(kap) - 2, -1, -1):
            acc = acc * cb + kap[m]
        if hi > lo:
            delta = ab.interval(lo, hi)
            der = kap[-1] * (len(kap) - 1)
            for m in range(len(kap) - 2, 0, -1):
                der = der * delta + kap[m] * m
            r = ab.interval(-(hi - lo) * 0.5, (hi - lo) * 0.5)
            r = r.union(arb(lo) - cb).union(arb(hi) - cb)
            acc = acc + der * r
        out = arb_mat(1, self.n)
        for j in range(self.n):
            r = ab.upper(s["C"][j] * tail)
            out[0, j] = acc[0, j] + arb(0, r)
        return out

    def D_series(self, lo: float, hi: float, precond: bool = False) -> arb_mat | None:
        """Enclosure of D(δ) = Δ(δ)/(δĥ) for δ ∈ [lo, hi] ⊂ [0, 1) (scaled series form);
        with ``precond`` of TᵀD(δ)T (T = self.T, see :meth:`Delta_direct`).

        Parameters
        ----------
        lo, hi : float
            The δ range [lo, hi] (units of ĥ).
        precond : bool, optional
            Enclose TᵀXT instead (T ≈ P^{-1/2}, see :meth:`Delta_direct`).

        Returns
        -------
        arb_mat or None
        """
        if self.series is None:
            return None
        Kt = self.Ktilde_series(lo, hi)
        if Kt is None:
            return None
        h = ab.interval(lo, hi) * self.hhat
        _, _, _, phi = self.zoh(h)
        G = self.A * phi + phi * self.B * Kt
        if precond and self.precond:
            # congruence by T ≈ P^{-1/2} (exact doubles, invertible): TᵀDT ≻ 0 ⟺ D ≻ 0,
            # and TᵀDT = −(ĜᵀP̂ + P̂Ĝ) − hĜᵀP̂Ĝ, Ĝ = T⁻¹GT, P̂ = TᵀPT ≈ I is well
            # conditioned (D itself has λ_max/λ_min up to ~1e4)
            G = self.Tinv * G * self.T
            P = self.Phat
        else:
            P = self.P
        PG = P * G
        return ab.sym(-(PG.transpose() + PG) - G.transpose() * PG * h)

    def E_series(self, lo: float, hi: float) -> arb_mat | None:
        """E(δ) = hG(h) from the series (for cross-checks).

        Parameters
        ----------
        lo, hi : float
            The δ range [lo, hi] (units of ĥ).

        Returns
        -------
        arb_mat or None
        """
        Kt = self.Ktilde_series(lo, hi)
        if Kt is None:
            return None
        h = ab.interval(lo, hi) * self.hhat
        _, _, _, phi = self.zoh(h)
        return (self.A * phi + phi * self.B * Kt) * h


def _majorant_tail(gamma: arb, M: int, dhi: float) -> arb | None:
    """Σ_{m>M} T_m/(m+1) ≤ T_{M+1}/((1 − q)(M+2)) with T_m = (γ)_m/m! δ^m and q ≥ every
    ratio T_{m+1}/T_m = δ(γ+m)/(m+1), m > M (monotone in m); None if q ≥ 1."""
    d = arb(dhi)
    T = arb(1)
    for m in range(1, M + 2):
        T = T * (gamma + (m - 1)) / m * d
    q1 = d * (gamma + M + 1) / (M + 2)
    q = arb(ab.upper(q1.union(d)))
    if not q < 1:
        return None
    return T / (1 - q) / (M + 2)
