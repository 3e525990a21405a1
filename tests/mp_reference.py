"""An independent mpmath implementation of the consistent closed loop, for the tests of the
k > 1 proof (homdisc_cli.verified.kstar).

Θ_k(δ, v)v is k steps x ↦ e^{hA}x + B_h ũ_h(x) of the sampled plant with the consistent
control ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_hⁿ)x (equation (22)) and h = δĥ,
ĥ = 1/(|μ|ρn), computed here in mpmath at 40 significant digits from the design's stored
numbers (A, B, K, K0, P, G_d) with nothing of homdisc's code: e^{hA} and B_h from one
exponential of [[A, B], [0, 0]]h, W_h = [B_h, A_hB_h, …], ‖x‖_d by Newton on
ln(yᵀPy) = 0 with y = e^{−sG_d}x, and Q_τ(r)x of the closed-form flow (Corollary 1):
ŝ = ln(1 + μρτr^μ)/(μρ), Q x = e^{(s − ρŝ)G_d}e^{Ãŝ}e^{−sG_d}x with Ã = A + BK0 + BK + ρG_d;
for μ < 0 and 1 + μρτr^μ ≤ 0 the flow has reached the origin within the window (Q = 0).
"""
from __future__ import annotations

import mpmath as mp
import numpy as np

DPS = 40


def _m(M, rows: int, cols: int) -> mp.matrix:
    a = np.asarray(M, dtype=float).reshape(rows, cols)
    return mp.matrix([[mp.mpf(float(v)) for v in row] for row in a])


class MpLoop:
    """The consistent closed loop of ``design`` in mpmath (``DPS`` digits)."""

    def __init__(self, design):
        n = self.n = int(design.n)
        with mp.workdps(DPS):
            self.A = _m(design.A, n, n)
            self.B = _m(design.B, n, 1)
            K, K0 = _m(design.K, 1, n), _m(design.K0, 1, n)
            self.P = _m(design.P, n, n)
            self.Gd = _m(design.Gd, n, n)
            self.mu, self.rho = mp.mpf(float(design.mu)), mp.mpf(float(design.rho))
            self.At = self.A + self.B * K0 + self.B * K + self.rho * self.Gd
            self.hhat = 1 / (abs(self.mu) * self.rho * n)

    def lognorm(self, x: mp.matrix) -> mp.mpf:
        """ln‖x‖_d (x ≠ 0): Newton on f(s) = ln(yᵀPy), y = e^{−sG_d}x, which is increasing
        in −s with slope ≥ 2β > 0; to the working precision."""
        def f(s):
            y = mp.expm(-s * self.Gd) * x
            q = (y.T * self.P * y)[0, 0]
            gy = self.Gd * y
            return mp.log(q), -2 * (gy.T * self.P * y)[0, 0] / q

        q0 = (x.T * self.P * x)[0, 0]
        s = mp.log(q0) / 2  # a start: exact where G_d = I
        for _ in range(200):
            fv, dv = f(s)
            step = fv / dv
            s -= step
            if abs(step) < mp.mpf(10) ** (-(DPS - 5)) * max(1, abs(s)):
                return s
        raise AssertionError("mp_reference: the norm's Newton iteration did not converge")

    def theta_logs(self, delta: float, v, k: int) -> list:
        """[ln‖x_1‖_d, …, ln‖x_k‖_d] along k steps from x_0 = v with h = δĥ (−inf where a
        state is exactly 0). ``v``: an mp.matrix n × 1 or a sequence of numbers."""
        n = self.n
        with mp.workdps(DPS):
            h = mp.mpf(float(delta)) * self.hhat
            aug = mp.zeros(n + 1, n + 1)
            for i in range(n):
                for j in range(n):
                    aug[i, j] = self.A[i, j] * h
                aug[i, n] = self.B[i, 0] * h
            E = mp.expm(aug)
            Ah = mp.matrix([[E[i, j] for j in range(n)] for i in range(n)])
            Bh = mp.matrix([[E[i, n]] for i in range(n)])
            W = mp.zeros(n, n)
            col = Bh
            for j in range(n):
                for i in range(n):
                    W[i, j] = col[i, 0]
                col = Ah * col
            wn = mp.inverse(W)[n - 1, :]
            Ahn = Ah ** n
            tau = n * h
            x = v if isinstance(v, mp.matrix) else mp.matrix([[mp.mpf(c)] for c in v])
            out = []
            for _ in range(k):
                if all(x[i, 0] == 0 for i in range(n)):
                    out.append(-mp.inf)
                    continue
                s = self.lognorm(x)
                c = self.mu * self.rho * tau * mp.exp(self.mu * s)
                if c <= -1:
                    Qx = mp.zeros(n, 1)
                else:
                    shat = mp.log1p(c) / (self.rho * self.mu)
                    y = mp.expm(-s * self.Gd) * x
                    Qx = mp.expm((s - self.rho * shat) * self.Gd) * (mp.expm(self.At * shat) * y)
                u = (wn * (Qx - Ahn * x))[0, 0]
                x = Ah * x + Bh * u
                out.append(self.lognorm(x) if any(x[i, 0] != 0 for i in range(n)) else -mp.inf)
            return out

    def face_point(self, T, face: int, coords) -> mp.matrix:
        """The unit vector v = Tx/‖Tx‖_P for the point x of the cube face ``face``
        (coordinate face // 2 fixed at +1 for an even, −1 for an odd face), the other
        coordinates ``coords`` in increasing order; T: the n × n exact doubles."""
        n = self.n
        with mp.workdps(DPS):
            it = iter(coords)
            xs = [mp.mpf(1 if face % 2 == 0 else -1) if i == face // 2 else mp.mpf(float(next(it)))
                  for i in range(n)]
            Tm = _m(T, n, n)
            z = Tm * mp.matrix([[c] for c in xs])
            return z / mp.sqrt((z.T * self.P * z)[0, 0])
