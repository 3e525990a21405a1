"""Perturbations and measurement noise: seeding and the exact one-sample effect."""

import numpy as np
import pytest
from scipy.integrate import quad_vec
from scipy.linalg import expm

from homdisc_cli.errors import SpecError
from homdisc_cli.simulation.noise import (
    ROLE_MEASUREMENT,
    ROLE_PERTURBATION,
    PerturbationEffect,
    Signal,
)

A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])


def test_seeded_repeatable_and_prefix_stable():
    s = Signal(kind="uniform", amplitude=0.3, seed=7)
    a, b = s.sequence(50, 3, 0.1), s.sequence(50, 3, 0.1)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(s.sequence(20, 3, 0.1), a[:20])  # horizon-independent
    assert np.all(np.abs(a) <= 0.3) and np.std(a) > 0.05
    other = Signal(kind="uniform", amplitude=0.3, seed=8).sequence(50, 3, 0.1)
    assert not np.allclose(a, other)


def test_roles_are_independent_streams():
    kw = dict(kind="gaussian", std=1.0, seed=3)
    p = Signal(role=ROLE_PERTURBATION, **kw).sequence(200, 2, 0.1)
    m = Signal(role=ROLE_MEASUREMENT, **kw).sequence(200, 2, 0.1)
    assert abs(np.corrcoef(p.ravel(), m.ravel())[0, 1]) < 0.2
    assert np.all(np.abs(p) <= 3.0)  # default clip 3·std


def test_sinusoid_values():
    s = Signal(kind="sinusoid", amplitude=2.0, frequency=3.0, phase=0.5)
    q = s.sequence(10, 3, 0.2)
    t = 0.2 * np.arange(10)
    np.testing.assert_allclose(q, np.repeat((2.0 * np.sin(3.0 * t + 0.5))[:, None], 3, 1))
    np.testing.assert_allclose(s.sinusoid_at(0.7, 3), 2.0 * np.sin(2.6) * np.ones(3))


@pytest.mark.parametrize("bad", [dict(kind="pink"), dict(kind="uniform", amplitude=-1.0),
                                 dict(kind="gaussian", std=1.0, clip=0.0),
                                 dict(kind="sinusoid", amplitude=float("nan"))])
def test_invalid_signals_raise(bad):
    with pytest.raises(SpecError):
        Signal(**bad)


def test_held_effect_equals_quadrature():
    """w_k = ∫₀^τ e^{A(τ−s)} q_k ds for a held q_k, against adaptive quadrature."""
    h = 0.3
    sig = Signal(kind="uniform", amplitude=1.0, seed=1)
    pe = PerturbationEffect(A, sig, h, taus=[0.1])
    q = sig.sequence(4, 3, h)
    W = pe.effects(q, h * np.arange(4))
    for k in range(4):
        for j, tau in enumerate([h, 0.1]):
            ref = quad_vec(lambda s, tau=tau, k=k: expm(A * (tau - s)) @ q[k], 0.0, tau,
                           epsabs=1e-14)[0]
            np.testing.assert_allclose(W[k, j], ref, rtol=1e-10, atol=1e-14)


def test_sinusoid_effect_equals_quadrature():
    h, a, w, ph = 0.25, 0.7, 5.0, 0.3
    sig = Signal(kind="sinusoid", amplitude=a, frequency=w, phase=ph)
    pe = PerturbationEffect(A, sig, h, taus=[0.05])
    t = h * np.arange(3)
    W = pe.effects(np.zeros((3, 3)), t)
    for k in range(3):
        for j, tau in enumerate([h, 0.05]):
            def f(s, tau=tau, k=k):
                return expm(A * (tau - s)) @ (a * np.sin(w * (t[k] + s) + ph) * np.ones(3))

            ref = quad_vec(f, 0.0, tau, epsabs=1e-14)[0]
            np.testing.assert_allclose(W[k, j], ref, rtol=1e-10, atol=1e-14)
