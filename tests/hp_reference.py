"""High-precision reference of the consistent control ũ_h (ball arithmetic, python-flint).

ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_hⁿ)x (equation (22)) evaluated by the direct formula
in Arb ball arithmetic at a precision raised until the enclosure of ũ is narrower than
1e-25 relative. Independent of homdisc's float code: the exact G_d = I + μG0 with G0 the
rational solution of the design equations (μ as the exact binary value of the float),
d(s) = expm(sG_d) by Arb, the norm ‖x‖_d by Newton on yᵀPy = 1 at high precision,
e^{hA}, B_h and W_h from the exact power series (A nilpotent), P, K, A, B as stored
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
        self.G0q = ab.exact_G0(design.A, B)
        assert self.G0q is not None, "reference needs Assumption 1 (exact G0)"
        self._cache: dict[int, dict] = {}

    def _data(self, prec: int) -> dict:
        if prec in self._cache:
            return self._cache[prec]
        d, n = self.d, self.n
        old = ctx.prec
        ctx.prec = prec
        try:
            mu = arb(float(d.mu))
            Gd = ab.qmat_to_arb(ab.qmat(np.eye(n)) + self.G0q * ab.q(float(d.mu)))
            A = ab.mat(d.A)
            B = ab.mat(np.asarray(d.B, dtype=float).reshape(n, 1))
            K = ab.mat(np.asarray(d.K, dtype=float).reshape(1, n))
            P = ab.mat(d.P)
            rho = arb(float(d.rho))
            At = A + B * K + Gd * rho
            h = arb(self.h)
            Ah, Bh, Ak = ab.eye(n), arb_mat(n, 1), ab.eye(n)
            fact = arb(1)
            for k in range(n):  # A nilpotent: e^{hA} = Σ A^k h^k/k!, B_h = Σ A^k B h^{k+1}/(k+1)!
                if k > 0:
                    Ah = Ah + Ak * (h ** k / fact)
                Bh = Bh + Ak * B * (h ** (k + 1) / (fact * (k + 1)))
                fact = fact * (k + 1)
                Ak = Ak * A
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
            Gd, P = D["Gd"], D["P"]

            def f(s):  # yᵀPy − 1 and its s-derivative, y = d(−s)x
                y = (Gd * (-s)).exp() * X
                gy = Gd * y
                return (y.transpose() * P * y)[0, 0] - 1, -2 * (gy.transpose() * P * y)[0, 0]

            xf = np.array([[float(X[i, 0].mid()) for i in range(n)]])
            s = arb(float(self.d.dil.lognorm(xf)[0]))
            for _ in range(200):
                fv, dv = f(s)
                step = fv / dv
                s = arb((s - step).mid())
                if abs(float(step.mid())) < 2.0 ** (-prec + 20) * max(1.0, abs(float(s.mid()))):
                    break
            y = (Gd * (-s)).exp() * X
            mu, rho, tau = D["mu"], D["rho"], D["tau"]
            c = mu * rho * tau * (mu * s).exp()
            if float(c.mid()) <= -1:  # μ < 0: origin reached within the window
                return -lin
            shat = (c).log1p() / (rho * mu)
            sigma = s - rho * shat
            Qx = (Gd * sigma).exp() * ((D["At"] * shat).exp() * y)
            return (D["wn"] * Qx)[0, 0] - lin
        finally:
            ctx.prec = old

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
        step 1e-12 in high precision; a smooth map, so 2 digits are plenty)."""
        x = np.asarray(x, dtype=float)
        u0 = self.u(x)
        if u0 == 0:
            return math.inf
        tot = 0.0
        with ab.precision(256):
            base = [arb(float(v)) for v in x]
        for i in range(self.n):
            if x[i] == 0:
                continue
            e = abs(x[i]) * 1e-12
            xp = list(base)
            xm = list(base)
            with ab.precision(512):
                xp[i] = base[i] + arb(e)
                xm[i] = base[i] - arb(e)
            up, um = self._uhp(xp), self._uhp(xm)
            tot += abs((up - um) / (2 * e)) * abs(x[i])
        return tot / abs(u0)

    def _uhp(self, x) -> float:
        prec = 256
        while prec <= 16384:
            v = self._u(x, prec)
            m, r = v.mid(), v.rad()
            if float(r) <= 1e-30 * abs(float(m)) or (float(m) == 0 and float(r) == 0):
                return float(m)
            prec *= 2
        raise AssertionError("reference did not converge")
