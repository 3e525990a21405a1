"""Canonical homogeneous norm and dilation (eq:dilation, eq:hom_norm, thm:hom_norm)."""

import warnings

import numpy as np
import pytest
from conftest import X_FT, X_FXT, Y_FT, Y_FXT
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

from homdisc_cli.core.dilation import Dilation, hnorm
from homdisc_cli.synthesis.design import design_controller

A3 = np.diag([1.0, 1.0], 1)
B3 = np.array([[0.0], [0.0], [1.0]])


@pytest.fixture(scope="module")
def ft():
    return design_controller(A3, B3, -0.25, 1.0, X=X_FT, Y=Y_FT)


@pytest.fixture(scope="module")
def rotated():
    """A dilation with a non-diagonal generator (nilpotent A in other coordinates)."""
    T = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 2.0]])
    A = T @ A3 @ np.linalg.inv(T)
    B = T @ B3
    return design_controller(A, B, -0.4, 1.5)


def brute_lognorm(x, Gd, P, lo=-60.0, hi=60.0):
    """Bisection on s with scipy expm at every evaluation (independent reference)."""
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        y = expm(-mid * Gd) @ x
        if y @ P @ y > 1.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def test_matches_bruteforce_bisection(ft, rotated):
    rng = np.random.default_rng(3)
    for d in (ft, rotated):
        X = rng.standard_normal((20, d.n)) * np.exp(rng.uniform(-5, 5, (20, 1)))
        s = d.dil.lognorm(X)
        ref = np.array([brute_lognorm(x, d.Gd, d.P) for x in X])
        np.testing.assert_allclose(np.exp(s), np.exp(ref), rtol=1e-12)


def test_zero_and_batch_shapes(ft):
    dil = ft.dil
    assert dil.norm(np.zeros(3)) == 0.0
    out = dil.norm(np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]]))
    assert out.shape == (2,) and out[0] == 0.0 and out[1] > 0
    assert out[1] == pytest.approx(dil.norm(np.array([1.0, 2.0, 3.0])), rel=1e-15)
    assert hnorm(np.array([1.0, 2.0, 3.0]), ft.Gd, ft.P) == pytest.approx(out[1], rel=1e-14)


@pytest.mark.parametrize("scale", [1e-300, 1e-200, 1e-50, 1.0, 1e50, 1e200, 1e300])
def test_extremes_finite_accurate_no_warning(ft, rotated, scale):
    rng = np.random.default_rng(7)
    for d in (ft, rotated):
        X = rng.standard_normal((200, d.n)) * scale
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            s, y = d.dil.lognorm(X, return_projection=True)
            r = d.dil.norm(X)
        assert np.all(np.isfinite(s)) and np.all(np.isfinite(r)) and np.all(r > 0)
        # defining property: ‖d(-s)x‖ = 1 (relative accuracy in s ~ eps·|s|)
        np.testing.assert_allclose(d.dil.pnorm(y), 1.0, rtol=1e-12, atol=0)
        # Theorem thm:hom_norm bracket
        lp = np.log(d.dil.pnorm(X / scale)) + np.log(scale)
        lo = np.minimum(lp / d.alpha, lp / d.beta) - 1e-9
        hi = np.maximum(lp / d.alpha, lp / d.beta) + 1e-9
        assert np.all((s >= lo) & (s <= hi))


def test_fixed_time_generator_lognorm_beyond_float_range():
    """G_d eigenvalues < 1 (mu > 0): ‖x‖_d can exceed the float range; lognorm stays finite."""
    X = X_FXT
    Y = Y_FXT
    d = design_controller(A3, B3, 0.25, 1.0, X=X, Y=Y)
    x = np.array([1.0, -1.0, 0.5]) * 1e300
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s, y = d.dil.lognorm(x, return_projection=True)
        r = d.dil.norm(x)
    assert np.isfinite(s) and s > np.log(1e300)
    assert d.dil.pnorm(y) == pytest.approx(1.0, rel=1e-12)
    assert r == np.inf  # true value > 1.8e308: saturates, silently


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3),
    st.floats(-20, 20),
)
def test_dilation_identity(ft, v, shift):
    """‖d(s)x‖_d = e^s ‖x‖_d."""
    x = np.array(v)
    dil = ft.dil
    assert dil.lognorm(dil.apply(shift, x)) == pytest.approx(dil.lognorm(x) + shift, abs=1e-11)
    np.testing.assert_allclose(dil.apply(shift, x), expm(shift * ft.Gd) @ x, rtol=1e-10,
                               atol=1e-12 * np.exp(2 * abs(shift)))


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(-10, 10), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3),
    st.floats(0.2, 5.0),
)
def test_unit_spheres_coincide(rotated, v, c):
    """‖x‖_d = 1 ⇔ ‖x‖ = 1 (and ‖x‖ < 1 ⇔ ‖x‖_d < 1)."""
    dil = rotated.dil
    x = np.array(v)
    u = x / dil.pnorm(x)
    assert dil.norm(u) == pytest.approx(1.0, abs=1e-13)
    if abs(c - 1.0) > 1e-6:
        assert (dil.norm(c * u) < 1.0) == (c < 1.0)


def test_d_matrix_and_apply_agree_with_expm(rotated):
    dil = rotated.dil
    s = np.array([-3.0, -0.1, 0.0, 2.5])
    D = dil.d(s)
    for k, sk in enumerate(s):
        np.testing.assert_allclose(D[k], expm(sk * rotated.Gd), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(dil.d(0.7), expm(0.7 * rotated.Gd), rtol=1e-10, atol=1e-12)


def test_non_monotone_weight_rejected():
    from homdisc_cli.errors import DesignError

    Gd = np.array([[1.0, 10.0], [0.0, 1.0]])
    with pytest.raises(DesignError, match="monotone"):
        Dilation(Gd, np.eye(2))


def test_defective_generator_falls_back_to_expm():
    """A Jordan-block generator (not diagonalizable) still gives a correct norm."""
    Gd = np.array([[1.0, 0.3], [0.0, 1.0]])
    dil = Dilation(Gd, np.eye(2))
    x = np.array([0.3, -2.0])
    s = dil.lognorm(x)
    assert np.linalg.norm(expm(-s * Gd) @ x) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("n, mu", [(8, -1.0), (5, -0.9), (6, -0.5)])
@pytest.mark.parametrize("scale", [1e-300, 1e-197, 1e300])
def test_widely_spread_generator_extremes(n, mu, scale):
    """G_d eigenvalues from 1 to 1 − μ(n−1): at extreme scales d(−s)x overflows for most s
    in the bracket; batch and single-state paths must still find the root (no overflow)."""
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    d = design_controller(A, B, mu, 1.0)
    X = np.random.default_rng(0).standard_normal((30, n)) * scale
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s, y = d.dil.lognorm(X, return_projection=True)
        s1 = np.array([d.dil.lognorm1(x)[0] for x in X])
    assert np.all(np.isfinite(y))
    np.testing.assert_allclose(d.dil.pnorm(y), 1.0, rtol=1e-12)
    np.testing.assert_allclose(s1, s, rtol=1e-14, atol=1e-12)


# ------------------------------------------------------------- the one Newton iteration
def _bisect_expm(x, d, tol=1e-15):
    """ln‖x‖_d by bisection on s with scipy expm, inside the Theorem 1 bracket padded by 1
    (independent of Dilation: the P-norm is taken on the scaled state)."""
    m = float(np.max(np.abs(x)))
    xh = x / m
    lp = np.log(m) + 0.5 * np.log(xh @ d.P @ xh)
    lo = min(lp / d.alpha, lp / d.beta) - 1.0
    hi = max(lp / d.alpha, lp / d.beta) + 1.0
    while hi - lo > tol * (1.0 + abs(lo)):
        mid = 0.5 * (lo + hi)
        y = expm(-mid * d.Gd) @ xh  # d(−s)x = m·d(−s)x̂: compare ‖d(−s)x̂‖² with 1/m²
        if np.log(y @ d.P @ y) + 2.0 * np.log(m) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("scale", [1e-30, 1e-5, 1.0, 1e5, 1e30])
def test_newton_matches_expm_bisection(ft, rotated, scale):
    rng = np.random.default_rng(11)
    for d in (ft, rotated):
        X = rng.standard_normal((6, d.n)) * scale
        ref = np.array([_bisect_expm(x, d) for x in X])
        np.testing.assert_allclose(d.dil.lognorm(X), ref, rtol=1e-13, atol=1e-13)
        one = np.array([d.dil.lognorm(x) for x in X])  # single-state path
        np.testing.assert_allclose(one, ref, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("scale", [1e-300, 1.0, 1e300])
def test_newton_warm_start_and_zero(ft, rotated, scale):
    """Any warm start (good, far off, NaN) gives the same root, for states up to the float
    limits (where the expm reference cannot be formed); the single-state path agrees;
    x = 0 gives −inf."""
    rng = np.random.default_rng(5)
    for d in (ft, rotated):
        X = rng.standard_normal((50, d.n)) * np.exp(rng.uniform(-5, 5, (50, 1))) * scale
        X[7] = 0.0
        ref = d.dil.lognorm(X)
        assert ref[7] == -np.inf
        for s0 in (ref + 1e-3, ref - 5.0, np.full(50, 300.0), np.full(50, np.nan)):
            s = d.dil.lognorm(X, s0=s0)
            assert s[7] == -np.inf
            np.testing.assert_allclose(s, ref, rtol=1e-14, atol=1e-14)
        one = np.array([d.dil.lognorm(x) for x in X])
        np.testing.assert_allclose(one, ref, rtol=1e-14, atol=1e-14)


def test_newton_four_iterations_for_typical_states(ft, monkeypatch):
    """From the Rayleigh-quotient start, 4 iterations reach rounding level for states with
    ‖x‖ in [1e-3, 1e3]."""
    import homdisc_cli.core.dilation as dm

    rng = np.random.default_rng(2)
    X = rng.standard_normal((2000, 3))
    X *= 10.0 ** rng.uniform(-3, 3, (2000, 1)) / np.linalg.norm(X, axis=1, keepdims=True)
    ref = ft.dil.lognorm(X)
    monkeypatch.setattr(dm, "NEWTON_MAXITER", 4)
    s = ft.dil.lognorm(X)
    assert np.max(np.abs(s - ref) / (1.0 + np.abs(ref))) <= 4e-16


def test_hnorm_cache_and_opnorm(ft):
    x = np.array([0.3, -0.2, 0.9])
    a = hnorm(x, ft.Gd, ft.P)
    assert hnorm(x, ft.Gd.copy(), ft.P.copy()) == a == ft.dil.norm(x)
    M = np.arange(9.0).reshape(3, 3)
    np.testing.assert_allclose(ft.dil.opnorm(np.stack([M, 2 * M]))[1], 2 * ft.dil.opnorm(M))
