"""The consistent control ũ_h against independent high-precision references over 1e-300..1e300.

For n = 1 (A = 0, B = 1) the closed loop is radial: ‖x(τ)‖_d^{−μ} = ‖x‖_d^{−μ} + μρτ
(equation (17)) with ‖x‖_d = (|x|√P)^{1/g}, G_d = g, so ũ_h = (x(nh) − x)/B_h in closed
form. The direct formula cancels by ≈ 1/δ_eff there, although the state map's factor
‖F‖ + ‖L‖ is 1: the switching rule must account for the control's own factor.
"""
from __future__ import annotations

import mpmath
import numpy as np
import pytest

from homdisc_cli.schemes.sampling import Sampler
from homdisc_cli.synthesis.design import design_controller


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
        for v in (u, u1):  # κ_x ≈ 1 + μ-ish for n = 1: 1e-13 (hp_reference.tolerance floor)
            # below the normal float range only absolute agreement is meaningful
            assert abs(v - ref) <= 1e-13 * abs(ref) + 1e-300, (x, v, ref)
            if abs(ref) > 1e-290:
                worst = max(worst, abs(v - ref) / abs(ref))
    assert 0 <= worst < 1e-13


def _chain_reference(d, h, x):
    """ũ_h(x) by the Arb reference of tests/hp_reference.py (the direct formula at a
    precision raised until its ball is tight, exact G_d): independent of the switch, the
    Gauss nodes and of any quadrature tolerance. (The former 30-digit mpmath integral
    reference had an absolute tolerance in effect: off by 2.2e-10 at x ≈ 2e-200.)"""
    from hp_reference import Reference

    return Reference(d, h).u(np.asarray(x, dtype=float))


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
    pytest.importorskip("flint")
    from hp_reference import Reference, tolerance

    R = Reference(d, h)
    ub = S.consistent_u(np.array(xs))
    for x, u in zip(xs, ub, strict=True):
        ref = R.u(np.asarray(x))
        if ref == 0:  # ũ below the double range (|x| ≈ 1e-300): only absolute agreement
            assert abs(S.consistent_u1(np.asarray(x))) <= 1e-290
            continue
        tol = tolerance(d, R, x, R.kappa(np.asarray(x)))  # from κ_x (hp_reference)
        u1 = S.consistent_u1(np.asarray(x))
        for v in (u, u1):  # below the normal range only absolute agreement is meaningful
            assert abs(v - ref) <= tol * abs(ref) + 1e-290, (x, v, ref, tol)
