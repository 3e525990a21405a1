"""High-precision reference of the consistent control ũ_h (ball arithmetic, python-flint).

ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_hⁿ)x (equation (22)) evaluated by the direct formula
in Arb ball arithmetic at a precision raised until the enclosure of ũ is narrower than
1e-25 relative. Independent of homdisc's float code: the exact G_d = I + μG0 with G0 the
rational solution of the design equations (μ as the exact binary value of the float),
d(s) = expm(sG_d) by Arb, the norm ‖x‖_d by Newton on yᵀPy = 1 at high precision,
e^{hA}, B_h from one Arb matrix exponential, W_h from them, P, K, A, B as stored
(each double is an exact ball). Cancellation costs digits, not accuracy: the precision
grows until the result's ball is tight, and the ball contains the exact value.

Also the componentwise condition number κ_x = Σ_i |∂ũ/∂x_i|·|x_i| / |ũ| of x ↦ ũ, by a
complex-step-free central difference at high precision.
"""
from __future__ import annotations

import math

import numpy as np
from flint import arb, arb_mat, ctx

from homdisc_cli.verified import arb as ab


class Reference:
    def __init__(self, design, h: float):
        self.d, self.h, self.n = design, float(h), design.n
        n = self.n
        B = np.asarray(design.B, dtype=float).reshape(n, 1)
        # the exact G0 of the design equations for the doubles A, B; None when they have no
        # exact rational solution (a float-rounded coordinate change): the stored G_d then
        self.G0q = ab.exact_G0(design.A, B)
        self._cache: dict[int, dict] = {}

    def _data(self, prec: int) -> dict:
        if prec in self._cache:
            return self._cache[prec]
        d, n = self.d, self.n
        old = ctx.prec
        ctx.prec = prec
        try:
            mu = arb(float(d.mu))
            if self.G0q is not None:
                Gd = ab.qmat_to_arb(ab.qmat(np.eye(n)) + self.G0q * ab.q(float(d.mu)))
            else:
                Gd = ab.mat(d.Gd)
            A = ab.mat(d.A)
            B = ab.mat(np.asarray(d.B, dtype=float).reshape(n, 1))
            K = ab.mat(np.asarray(d.K, dtype=float).reshape(1, n))
            P = ab.mat(d.P)
            rho = arb(float(d.rho))
            # the closed-form flow is that of the nominal loop A0 = A + B K0 (nilpotent; A0 = A
            # for an integrator chain), the sampled plant below is the real one (A, B)
            K0 = ab.mat(np.asarray(d.K0, dtype=float).reshape(1, n))
            At = A + B * K0 + B * K + Gd * rho
            h = arb(self.h)
            # e^{hA} and B_h = ∫_0^h e^{tA}dt B from one exponential of [[A, B], [0, 0]]h
            Aug = arb_mat(n + 1, n + 1)
            for i in range(n):
                for j in range(n):
                    Aug[i, j] = A[i, j] * h
                Aug[i, n] = B[i, 0] * h
            Eaug = Aug.exp()
            Ah = arb_mat([[Eaug[i, j] for j in range(n)] for i in range(n)])
            Bh = arb_mat([[Eaug[i, n]] for i in range(n)])
            W = arb_mat(n, n)
            col = Bh
            for j in range(n):
                for i in range(n):
                    W[i, j] = col[i, 0]
                col = Ah * col
            Winv = W.inv()
            wn = arb_mat([[Winv[n - 1, j] for j in range(n)]])
            Ahn = ab.eye(n)
            for _ in range(n):
                Ahn = Ahn * Ah
            data = dict(mu=mu, rho=rho, Gd=Gd, At=At, P=P, wn=wn, wnAhn=wn * Ahn,
                        tau=h * n)
        finally:
            ctx.prec = old
        self._cache[prec] = data
        return data

    def _norm(self, X, D: dict, prec: int):
        """s = ln‖x‖_d (Newton on yᵀPy = 1 at the working precision) and y = d(−s)x."""
        n = self.n
        Gd, P = D["Gd"], D["P"]

        def f(s):  # ln(yᵀPy) and its s-derivative, y = d(−s)x (nearly linear in s: Newton
            # converges from far away too, where the float norm is off for a non-normal G_d)
            y = (Gd * (-s)).exp() * X
            gy = Gd * y
            q = (y.transpose() * P * y)[0, 0]
            return q.log(), -2 * (gy.transpose() * P * y)[0, 0] / q

        xf = np.array([[float(X[i, 0].mid()) for i in range(n)]])
        s = arb(float(self.d.dil.lognorm(xf)[0]))
        for _ in range(200):
            fv, dv = f(s)
            step = fv / dv
            s = arb((s - step).mid())
            if abs(float(step.mid())) < 2.0 ** (-prec + 20) * max(1.0, abs(float(s.mid()))):
                break
        # the root is known only to the last Newton step (quadratic convergence: the next
        # one is far smaller): enclose it, so that the cancellation in ũ, which amplifies
        # an error in s as much as any rounding, widens the result's ball and raises the
        # precision instead of returning a tight ball around a wrong value
        fv, dv = f(s)
        r = 4 * abs(float((fv / dv).mid())) + 2.0 ** (-prec) * max(1.0, abs(float(s.mid())))
        s = arb(s.mid(), r)
        return s, (Gd * (-s)).exp() * X

    def _u(self, x, prec: int) -> arb:
        D = self._data(prec)
        n = self.n
        old = ctx.prec
        ctx.prec = prec
        try:
            X = arb_mat([[v] for v in x]) if isinstance(x[0], arb) else ab.mat(
                np.asarray(x, dtype=float).reshape(n, 1))
            lin = (D["wnAhn"] * X)[0, 0]
            if all(X[i, 0] == 0 for i in range(n)):
                return arb(0)
            s, y = self._norm(X, D, prec)
            mu, rho, tau = D["mu"], D["rho"], D["tau"]
            c = mu * rho * tau * (mu * s).exp()
            if float(c.mid()) <= -1:  # μ < 0: origin reached within the window
                return -lin
            shat = (c).log1p() / (rho * mu)
            sigma = s - rho * shat
            Qx = (D["Gd"] * sigma).exp() * ((D["At"] * shat).exp() * y)
            return (D["wn"] * Qx)[0, 0] - lin
        finally:
            ctx.prec = old

    def advance(self, x, tau: float) -> np.ndarray:
        """x(t+τ) = Q_τ(‖x‖_d)x of the exact closed loop (Corollary 1), rounded to doubles
        (every component's ball narrower than 1e-25 × max |x(t+τ)|)."""
        n = self.n
        prec = 128
        while prec <= 16384:
            D = self._data(prec)
            old = ctx.prec
            ctx.prec = prec
            try:
                X = ab.mat(np.asarray(x, dtype=float).reshape(n, 1))
                s, y = self._norm(X, D, prec)
                mu, rho = D["mu"], D["rho"]
                c = mu * rho * arb(float(tau)) * (mu * s).exp()
                if float(c.mid()) <= -1:
                    return np.zeros(n)
                shat = c.log1p() / (rho * mu)
                Qx = (D["Gd"] * (s - rho * shat)).exp() * ((D["At"] * shat).exp() * y)
            finally:
                ctx.prec = old
            mids = np.array([float(Qx[i, 0].mid()) for i in range(n)])
            rads = np.array([float(Qx[i, 0].rad()) for i in range(n)])
            if np.all(rads <= 1e-25 * np.max(np.abs(mids))):
                return mids
            prec *= 2
        raise AssertionError(f"reference did not converge at x = {x}")

    def gd_deviation(self) -> float:
        """max |stored G_d − exact G_d| (0 without an exact G0)."""
        if self.G0q is None:
            return 0.0
        Gq = ab.qmat(np.eye(self.n)) + self.G0q * ab.q(float(self.d.mu))
        return float(np.max(np.abs(np.asarray(self.d.Gd, dtype=float)
                                   - np.array(Gq.tolist(), dtype=float))))

    def u(self, x, rel: float = 1e-25) -> float:
        """ũ_h(x) rounded to the nearest double (the ball is checked to be narrower than
        ``rel`` relative, raising the precision as needed)."""
        prec = 128
        while prec <= 16384:
            v = self._u(x, prec)
            m, r = float(v.mid()), float(v.rad())
            if m == 0 and r == 0:
                return 0.0
            if r <= rel * abs(m):
                return m
            prec *= 2
        raise AssertionError(f"reference did not converge at x = {x}")

    def kappa(self, x) -> float:
        """Componentwise condition number κ_x of x ↦ ũ_h (central differences at a relative
        step 1e-20 in high precision: the derivative at the float state itself, also where
        ũ varies on the scale of its last digits, as for a non-normal G_d far out)."""
        x = np.asarray(x, dtype=float)
        u0 = self.u(x)
        if u0 == 0:
            return math.inf
        with ab.precision(256):
            base = [arb(float(v)) for v in x]
            tot = arb(0)
        for i in range(self.n):
            if x[i] == 0:
                continue
            e = abs(x[i]) * 1e-20
            xp = list(base)
            xm = list(base)
            with ab.precision(1024):
                xp[i] = base[i] + arb(e)
                xm[i] = base[i] - arb(e)
            up, um = self._uhp(xp), self._uhp(xm)
            with ab.precision(1024):  # in Arb: the terms may exceed the double range
                tot = tot + abs((up - um) / (2 * arb(e))) * abs(arb(float(x[i])))
        with ab.precision(1024):
            k = float((tot / abs(arb(u0))).mid())
        return k if math.isfinite(k) else math.inf

    def _uhp(self, x) -> arb:
        prec = 256
        while prec <= 16384:
            v = self._u(x, prec)
            m, r = v.mid(), v.rad()
            if float(r) <= 1e-45 * abs(float(m)) or (float(m) == 0 and float(r) == 0):
                return m
            prec *= 2
        raise AssertionError("reference did not converge")


EPS = float(np.finfo(float).eps)


def tolerance(d, ref: Reference, x, kappa: float) -> float:
    """Relative tolerance for ũ_h at the float state x (relative to |ũ|):

        tol = max(1e-13, 16·n·eps·κ_x) + 2·eps·|s|·λ_max·(1 + κ_x) + κ_x·|s|·ΔG

    - κ_x = Σ_i |∂ũ/∂x_i|·|x_i| / |ũ| (:meth:`Reference.kappa`), the componentwise
      condition number of x ↦ ũ: a dot product of length n is accurate to n·eps·κ (γ_n
      of the standard rounding analysis); 16 covers the stages in sequence (norm,
      dilation, rotation, the quadrature's sum over its nodes, the final subtraction);
      1e-13 is the accuracy target for well-conditioned states;
    - s = ln‖x‖_d is a double: its absolute error is ≥ eps·|s|/2 whatever the algorithm.
      The formulas take y = d(−s)x with that s; their derivative in s at fixed x is
      componentwise at most λ_max(G_d)·|y| (d/ds d(−s) = −G_d d(−s)), which the
      cancellation in ũ amplifies like any componentwise perturbation: (1 + κ_x);
    - ΔG = |stored G_d − exact G_d| (the rounding of 1 + μk to doubles): d(s) = e^{sG_d}
      then carries a componentwise relative error |s|·ΔG, amplified by κ_x;
    - all of it × :func:`coordinates_condition` (1 in chain coordinates).
    """
    s = abs(float(d.dil.lognorm(np.asarray(x, dtype=float)[None])[0]))
    lam = float(np.max(np.abs(np.linalg.eigvals(np.asarray(d.Gd, dtype=float)))))
    base = (max(1e-13, 16 * d.n * EPS * kappa) + 2 * EPS * s * lam * (1 + kappa)
            + kappa * s * ref.gd_deviation())
    return base * coordinates_condition(d)


def coordinates_condition(d) -> float:
    """Design.coordinates_condition (1 in chain coordinates): every evaluation works in the
    eigen-coordinates of G_d (d(s) = V e^{Λs} V⁻¹), so the rounding of V⁻¹x enters
    multiplied by it — a property of the plant's coordinates, not of x ↦ ũ."""
    return d.coordinates_condition
