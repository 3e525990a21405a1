"""The consistent control ũ_h against an independent 50-digit reference over 1e-300..1e300.

For n = 1 (A = 0, B = 1) the closed loop is radial: ‖x(τ)‖_d^{−μ} = ‖x‖_d^{−μ} + μρτ
(equation (17)) with ‖x‖_d = (|x|√P)^{1/g}, G_d = g, so ũ_h = (x(nh) − x)/B_h in closed
form. The direct formula cancels by ≈ 1/δ_eff there, although the state map's factor
‖F‖ + ‖L‖ is 1: the switching rule must account for the control's own factor.
"""
from __future__ import annotations

import mpmath
import numpy as np
import pytest

from homdisc_cli.design import design_controller
from homdisc_cli.sampling import Sampler


def _n1_reference(d, h, x):
    with mpmath.workdps(50):
        g = mpmath.mpf(float(d.Gd[0, 0]))
        sp = mpmath.sqrt(mpmath.mpf(float(d.P[0, 0])))
        mu, rho, tau = mpmath.mpf(d.mu), mpmath.mpf(d.rho), mpmath.mpf(h)  # n = 1: τ = h
        X = mpmath.mpf(x)
        r = (abs(X) * sp) ** (1 / g)
        c = mu * rho * tau * r ** mu
        if 1 + c <= 0:  # μ < 0: the origin is reached within the window
            dx = -X
        else:  # x(τ) − x = x·((1 + c)^{−g/μ} − 1), without cancellation
            dx = X * mpmath.expm1(-(g / mu) * mpmath.log1p(c))
        Bh = mpmath.mpf(float(d.B[0, 0])) * tau  # A = 0
        return float(dx / Bh)


@pytest.mark.parametrize("mu,rho,h", [(0.5, 2.0, 0.2), (-0.5, 1.0, 0.1), (0.25, 1.0, 1.0)])
def test_n1_consistent_control_matches_closed_form(mu, rho, h):
    d = design_controller(A=[[0.0]], B=[[1.0]], mu=mu, rho=rho)
    S = Sampler(d, h)
    xs = [sgn * 10.0 ** e for e in range(-300, 301, 7) for sgn in (1.0, -1.0)]
    xs += [sgn * 10.0 ** e * 3.7 for e in (-100, -20, -3, 0, 3, 20) for sgn in (1.0, -1.0)]
    ub = S.consistent_u(np.array(xs)[:, None])
    worst = 0.0
    for x, u in zip(xs, ub, strict=True):
        ref = _n1_reference(d, h, x)
        u1 = S.consistent_u1(np.array([x]))
        for v in (u, u1):  # 5e-12: eps·κ ≤ QUAD_TOL = 1e-12 at the switch, a few ulps more
            # below the normal float range only absolute agreement is meaningful
            assert abs(v - ref) <= 5e-12 * abs(ref) + 1e-300, (x, v, ref)
            if abs(ref) > 1e-290:
                worst = max(worst, abs(v - ref) / abs(ref))
    assert 0 <= worst < 5e-12


def _chain_reference(d, h, x):
    """ũ_h(x) = e_nᵀW_h⁻¹∫_0^τ e^{A(τ−t)}B u(x(t)) dt (variation of constants, τ = nh) in
    mpmath at 30 digits by adaptive quadrature: the exact closed loop u(x(t)) =
    e^{(1+μ)(s−ρŝ)}K e^{Ãŝ}d(−s)x, ŝ(t) = ln(1 + μρt‖x‖_d^μ)/(ρμ) (Corollary 1), s by
    root finding on yᵀPy = 1; W_h = [B_h, A_hB_h, …] exactly. Independent of the switch
    and the Gauss nodes (and free of the direct formula's cancellation)."""
    n = d.n
    g = [float(d.Gd[i, i]) for i in range(n)]
    assert np.allclose(d.Gd, np.diag(g), rtol=0, atol=0)  # chains: G_d diagonal
    lnr = float(d.dil.lognorm(np.asarray(x, dtype=float)[None])[0])
    with mpmath.workdps(30):
        M = mpmath.matrix

        def mat(a):
            return M([[mpmath.mpf(float(v)) for v in row] for row in np.atleast_2d(a)])

        X = M([mpmath.mpf(float(v)) for v in x])
        P, A, B, K = mat(d.P), mat(d.A), mat(d.B), mat(d.K)
        mu, rho, tau, h_ = (mpmath.mpf(v) for v in (d.mu, d.rho, n * h, h))
        Gd = mpmath.diag([mpmath.mpf(v) for v in g])
        At = A + B * K + rho * Gd

        def dil(s, v):
            return M([mpmath.exp(s * g[i]) * v[i] for i in range(n)])

        s = mpmath.findroot(lambda s: (dil(-s, X).T * P * dil(-s, X))[0] - 1, mpmath.mpf(lnr))
        y = dil(-s, X)
        rate = mu * rho * mpmath.exp(mu * s)
        t_end = tau if (mu > 0 or rate * tau > -1) else -1 / rate  # μ < 0: origin reached

        def integrand(t, i):
            sh = mpmath.log1p(rate * t) / (rho * mu)
            u = mpmath.exp((1 + mu) * (s - rho * sh)) * (K * (mpmath.expm(At * sh) * y))[0]
            return (mpmath.expm(A * (tau - t)) * B)[i] * u

        vi = M([mpmath.quad(lambda t, i=i: integrand(t, i), [0, t_end]) for i in range(n)])
        Ah = mpmath.expm(A * h_)
        Bh = M([0] * n)
        Ak = mpmath.eye(n)
        for k in range(n):  # A nilpotent: B_h = Σ A^k B h^{k+1}/(k+1)!
            Bh += Ak * B * h_ ** (k + 1) / mpmath.factorial(k + 1)
            Ak = Ak * A
        W = M(n, n)
        col = Bh
        for j in range(n):
            for i in range(n):
                W[i, j] = col[i]
            col = Ah * col
        return float(mpmath.lu_solve(W, vi)[n - 1])


@pytest.mark.slow
@pytest.mark.parametrize("n,mu,rho,h", [(2, 0.3, 1.0, 0.1), (2, -0.4, 1.0, 0.2)])
def test_chain_consistent_control_matches_high_precision(n, mu, rho, h):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    d = design_controller(A=A, B=B, mu=mu, rho=rho)
    S = Sampler(d, h)
    rng = np.random.default_rng(n)
    V = rng.normal(size=(3, n))
    # Euclidean scales 1e-300.. and scales around the switch (δ_eff = 1e-6..0.5); the
    # integral reference is used where δ_eff ≤ 0.5 (no transient to resolve)
    s_of = (np.log(np.geomspace(1e-6, 0.5, 9)) - np.log(abs(mu) * rho * n * h)) / mu
    xs = [e * v for v in V[:2] for e in 10.0 ** np.arange(-300, 0, 50.0)]
    xs += [d.dil.apply(np.array([sk]), (v / d.dil.norm(v[None]))[None])[0]
           for v in V[:2] for sk in s_of]
    lnr = d.dil.lognorm(np.array(xs))
    lim = np.log(0.5) - np.log(abs(mu) * rho * n * h)
    xs = [x for x, r in zip(xs, lnr, strict=True) if mu * r <= lim]
    ub = S.consistent_u(np.array(xs))
    worst = 0.0
    for x, u in zip(xs, ub, strict=True):
        ref = _chain_reference(d, h, x)
        u1 = S.consistent_u1(np.asarray(x))
        for v in (u, u1):  # 5e-12: eps·κ ≤ QUAD_TOL = 1e-12 at the switch, a few ulps more
            assert abs(v - ref) <= 5e-12 * abs(ref) + 1e-300, (x, v, ref)
            if abs(ref) > 1e-290:
                worst = max(worst, abs(v - ref) / abs(ref))
    assert 0 <= worst < 5e-12
