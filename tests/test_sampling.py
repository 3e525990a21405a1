"""Sampled-time core (SPEC §5, §6): ZOH, W_h, the closed-form flow Q_τ, F_h, the symmetry of
z_h and ũ_h, the convergence ũ_h → u, and the single-state fast paths.

Issue #3 items (d) Q_τ vs solve_ivp, (e) F_h^n ≈ 0, (f) dilation symmetry (hypothesis),
(g) ũ_h → u at least linearly in h.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from conftest import CONFIGS
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from homdisc_cli.core.control import continuous_control, continuous_control1
from homdisc_cli.core.flow import Flow
from homdisc_cli.schemes.sampling import (
    SCHEMES,
    Sampler,
    controllability_Wh,
    make_scheme,
    zoh,
    zoh_integral,
)
from homdisc_cli.spec.config import load_spec
from homdisc_cli.synthesis.design import design_controller, remark_XY

PAPER = ("paper_si_ft", "paper_si_fxt", "paper_remark_n2")


@functools.cache
def _design(name: str):
    sp = load_spec(CONFIGS / f"{name}.yaml")
    return sp, design_controller(**sp.design_kwargs())


@pytest.fixture(scope="module", params=PAPER)
def paper(request):
    sp, d = _design(request.param)
    return sp, d, Sampler(d, sp.h)


@pytest.fixture(scope="module")
def ft():
    sp, d = _design("paper_si_ft")
    return sp, d, Sampler(d, sp.h)


def _states(d, N=20, seed=0, scale=1.0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, d.n))
    return scale * X / d.dil.norm(X)[:, None]


# --------------------------------------------------------------------- ZOH, W_h
def test_zoh_against_quadrature():
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -0.5, 0.2]])
    B = np.array([[0.0], [0.3], [1.0]])
    h = 0.37
    Ah, Bh = zoh(A, B, h)
    assert np.allclose(Ah, expm(A * h), rtol=0, atol=1e-14)
    sol = solve_ivp(lambda t, y: A @ y + B[:, 0], (0, h), np.zeros(3), rtol=1e-12, atol=1e-14)
    assert np.allclose(Bh[:, 0], sol.y[:, -1], atol=1e-11)
    G = zoh_integral(A, h)
    assert np.allclose(G @ B, Bh, atol=1e-14)


def test_zoh_chain_closed_form():
    # triple integrator: A_h = [[1,h,h²/2],[0,1,h],[0,0,1]], B_h = [h³/6, h²/2, h]
    A = np.diag([1.0, 1.0], 1)
    h = 0.2
    Ah, Bh = zoh(A, np.array([[0], [0], [1.0]]), h)
    assert np.allclose(Ah, [[1, h, h * h / 2], [0, 1, h], [0, 0, 1]], atol=1e-15)
    assert np.allclose(Bh[:, 0], [h**3 / 6, h**2 / 2, h], atol=1e-15)


def test_Wh_columns_and_inverse(paper):
    sp, d, S = paper
    W = controllability_Wh(S.Ah, S.Bh)
    assert np.allclose(W[:, 0], S.Bh[:, 0])
    assert np.allclose(W[:, -1], np.linalg.matrix_power(S.Ah, d.n - 1) @ S.Bh[:, 0])
    assert np.allclose(S.Wh_inv @ W, np.eye(d.n), atol=1e-9)


# --------------------------------------------------------------------- (e) F_h^n = 0
@pytest.mark.parametrize("h", [0.01, 0.05, 0.2, 1.0])
def test_F_nilpotent(paper, h):
    sp, d, _ = paper
    S = Sampler(d, h)
    Fn = np.linalg.matrix_power(S.Fh, d.n)
    assert S.F_nilpotency_residual < 1e-9
    assert np.linalg.norm(Fn) < 1e-9 * max(1.0, np.linalg.norm(S.Fh)) ** d.n
    # F_h^{n-1} is not zero (the nilpotency index is n)
    assert np.linalg.norm(np.linalg.matrix_power(S.Fh, d.n - 1)) > 1e-6


def test_Fh_Lh_definitions(ft):
    _, d, S = ft
    assert np.allclose(S.Lh, np.outer(S.Bh[:, 0], S.Wh_inv[-1]))
    assert np.allclose(S.Fh, S.Ah - S.Lh @ np.linalg.matrix_power(S.Ah, d.n))
    assert S.hhat == pytest.approx(1.0 / (abs(d.mu) * d.rho * d.n))


# --------------------------------------------------------------------- (d) Q_τ vs ODE
def _ode_closed_loop(d, x0, tau):
    def rhs(t, x):
        return d.A @ x + d.B @ continuous_control(d, x)

    sol = solve_ivp(rhs, (0, tau), x0, method="DOP853", rtol=1e-12, atol=1e-13)
    assert sol.success
    return sol.y[:, -1]


@pytest.mark.parametrize("name", PAPER)
@pytest.mark.parametrize("tau", [0.05, 0.3, 1.0])
def test_flow_against_solve_ivp(name, tau):
    _, d = _design(name)
    fl = Flow(d)
    assert fl.skew_residual < 1e-8
    for x0 in _states(d, N=3, seed=1, scale=2.0):
        if d.mu < 0:  # stay clear of the finite settling time (the ODE is not Lipschitz at 0)
            tau = min(tau, 0.7 * d.dil.norm(x0) ** (-d.mu) / (-d.mu * d.rho))
        ref = _ode_closed_loop(d, x0, tau)
        got = fl.advance(tau, x0)
        assert np.linalg.norm(got - ref) <= 1e-8 * max(1.0, np.linalg.norm(x0))
        assert np.allclose(fl.Q(tau, d.dil.norm(x0)) @ x0, got, rtol=1e-10, atol=1e-12)
        assert np.allclose(fl.advance1(tau, x0), got, rtol=1e-10, atol=1e-13)


def test_flow_decay_law(paper):
    # ‖x(t)‖_d^{-μ} = ‖x0‖_d^{-μ} + μρt  (SPEC §3 step 4)
    sp, d, S = paper
    fl = S.flow
    x0 = _states(d, N=1, seed=2, scale=1.5)[0]
    r0 = d.dil.norm(x0)
    for t in (0.1, 0.5, 1.0):
        arg = r0 ** (-d.mu) + d.mu * d.rho * t
        x = fl.advance(t, x0)
        if arg <= 0:
            assert np.all(x == 0)
        else:
            assert d.dil.norm(x) == pytest.approx(arg ** (-1.0 / d.mu), rel=1e-9)


def test_flow_reaches_zero_exactly_for_negative_mu(ft):
    _, d, S = ft
    x0 = np.array([1.0, -1.0, 0.0])
    T = d.dil.norm(x0) ** (-d.mu) / (-d.mu * d.rho)
    assert np.all(S.flow.advance(T * 1.0001, x0) == 0)
    assert np.linalg.norm(S.flow.advance(T * 0.99, x0)) > 0


# --------------------------------------------------------------------- full scheme block
def test_full_block_hits_flow(paper):
    # x_{k+n} of the ZOH plant under the full block equals Q_{nh}(‖x_k‖_d) x_k
    sp, d, S = paper
    for x in _states(d, N=5, seed=3, scale=3.0):
        block = S.full_block(x[None])[0]  # [u_{k+n-1}, ..., u_k]
        y = x.copy()
        for u in block[::-1]:
            y = S.Ah @ y + S.Bh[:, 0] * u
        target = S.flow.advance(S.tau, x)
        assert np.allclose(y, target, rtol=1e-8, atol=1e-10 * np.linalg.norm(x))
        assert np.allclose(S.full_block1(x), block, rtol=1e-9, atol=1e-9)


def test_consistent_is_last_row_of_full(paper):
    sp, d, S = paper
    X = _states(d, N=10, seed=4)
    assert np.allclose(S.consistent_u(X), S.full_block(X)[:, -1], rtol=1e-12, atol=1e-12)


def test_closed_loop_M_matches_z(paper):
    sp, d, S = paper
    X = _states(d, N=6, seed=5, scale=0.7)
    r = d.dil.norm(X)
    M = S.M(r)
    Z = np.einsum("kij,kj->ki", M, X)
    assert np.allclose(Z, S.z(X), rtol=1e-10, atol=1e-12)
    Zu = X @ S.Ah.T + S.consistent_u(X)[:, None] * S.Bh[:, 0]
    assert np.allclose(Zu, S.z(X), rtol=1e-10, atol=1e-12)


# --------------------------------------------------------------------- (f) symmetry
_S = st.floats(min_value=-2.0, max_value=2.0, allow_nan=False)
_V = st.lists(st.floats(min_value=-1.0, max_value=1.0, allow_nan=False), min_size=3, max_size=3)


def _symmetry_check(d, h, s, v):
    x = np.asarray(v, dtype=float)
    if np.linalg.norm(x) < 1e-3:
        x = x + np.array([0.5, -0.3, 0.2])[: d.n]
    S1 = Sampler(d, h)
    S2 = Sampler(d, np.exp(d.mu * s) * h)
    dx = d.dil.apply(s, x)
    # z_h(d(s)x) = d(s) z_{e^{μs}h}(x)
    lhs, rhs = S1.z(dx), d.dil.apply(s, S2.z(x))
    assert np.linalg.norm(lhs - rhs) <= 1e-9 * max(np.linalg.norm(rhs), np.linalg.norm(dx))
    # ũ_h(d(s)x) = e^{s(1+μ)} ũ_{e^{μs}h}(x)
    lu = float(S1.consistent_u(dx[None])[0])
    ru = float(np.exp(s * (1 + d.mu)) * S2.consistent_u(x[None])[0])
    scale = abs(lu) + abs(float(S1.wnAhn @ dx)) + 1e-300
    assert abs(lu - ru) <= 1e-9 * scale


@settings(max_examples=40, deadline=None)
@given(s=_S, v=_V)
def test_symmetry_ft(s, v):
    sp, d = _design("paper_si_ft")
    _symmetry_check(d, sp.h, s, v)


@settings(max_examples=40, deadline=None)
@given(s=_S, v=_V)
def test_symmetry_fxt(s, v):
    sp, d = _design("paper_si_fxt")
    _symmetry_check(d, sp.h, s, v)


@settings(max_examples=30, deadline=None)
@given(s=_S, v=_V.map(lambda v: v[:2]), mu=st.sampled_from([-1.0, -0.5]))
def test_symmetry_remark(s, v, mu):
    X, Y = remark_XY(mu, 2.0)
    d = design_controller([[0, 1], [0, 0]], [[0], [1]], mu, 2.0, X=X, Y=Y)
    _symmetry_check(d, 0.05, s, v)


def test_dilation_identities(paper):
    sp, d, _ = paper
    for s in (-1.3, 0.4, 2.2):
        D = d.dil.d(s)
        assert np.allclose(d.A @ D, np.exp(d.mu * s) * D @ d.A, atol=1e-12)
        assert np.allclose(D @ d.B, np.exp(s) * d.B, atol=1e-12)
        x = _states(d, N=1, seed=7)[0]
        assert d.dil.norm(D @ x) == pytest.approx(np.exp(s) * d.dil.norm(x), rel=1e-10)


# --------------------------------------------------------------------- (g) ũ_h → u
@pytest.mark.parametrize("name", PAPER)
def test_consistent_control_converges_linearly(name):
    _, d = _design(name)
    X = np.vstack([_states(d, N=30, seed=8), _states(d, N=10, seed=9, scale=3.0)])
    u = continuous_control(d, X)[:, 0]
    hs = 0.04 * 2.0 ** -np.arange(7)
    errs = np.array([np.max(np.abs(Sampler(d, h).consistent_u(X) - u)) for h in hs])
    assert np.all(np.diff(errs) < 0)
    # halving h at least halves the error (up to 10%): O(h) or better
    ratios = errs[:-1] / errs[1:]
    assert np.all(ratios > 1.7), ratios
    # and err/h stays bounded
    assert np.max(errs / hs) < 2.0 * (errs / hs)[-1] + 1e-12
    assert errs[-1] < 0.05 * np.max(np.abs(u))


# --------------------------------------------------------------------- fast paths
@pytest.mark.parametrize("name", PAPER + ("sdp_nilpotent_rotated",))
def test_fast_paths_match_batch(name):
    sp, d = _design(name)
    S = Sampler(d, sp.h)
    rng = np.random.default_rng(10)
    X = rng.normal(size=(60, d.n)) * 10.0 ** rng.uniform(-6, 6, size=(60, 1))
    X[0] = 0.0
    s_b, y_b = d.dil.lognorm(X, return_projection=True)
    for i, x in enumerate(X):
        s1, y1 = d.dil.lognorm1(x)
        if i == 0:
            assert s1 == -np.inf and np.all(y1 == 0)
            continue
        assert s1 == pytest.approx(s_b[i], rel=1e-13, abs=1e-13)
        assert np.allclose(y1, y_b[i], atol=1e-11)
    ub = continuous_control(d, X)
    u1 = np.array([continuous_control1(d, x) for x in X])
    assert np.allclose(u1, ub, rtol=1e-10, atol=1e-12 * np.abs(ub).max())
    # the consistent control is a difference of two large terms for large ‖x‖ (μ<0):
    # compare relative to the size of the terms
    cb = S.consistent_u(X)
    c1 = np.array([S.consistent_u1(x) for x in X])
    scale = np.abs(X @ S.wnAhn) + np.abs(cb) + 1e-300
    assert np.all(np.abs(c1 - cb) <= 1e-9 * scale)
    for nm in ("explicit", "semi_implicit"):
        sch = make_scheme(nm, d, sp.h, S)
        one = np.array([sch.control(x) for x in X[:10]])
        bat = sch.batch(X[:10])
        assert np.allclose(one, bat, rtol=1e-8, atol=1e-9 * np.abs(bat).max())


def test_scheme_interface(ft):
    sp, d, S = ft
    x = np.array([1.0, -1.0, 0.0])
    for nm in SCHEMES:
        sch = make_scheme(nm, d, sp.h, S)
        assert sch.name == nm
        sch.reset()
        u = sch.control(x)
        assert u.shape == (1,) and np.isfinite(u).all()
    cont = make_scheme("continuous", d, sp.h)
    assert cont.exact_flow
    assert np.allclose(cont.advance(0.3, x), Flow(d).advance(0.3, x), rtol=1e-10)
    assert np.allclose(cont.continuous(x), continuous_control(d, x))
    full = make_scheme("full", d, sp.h, S)
    block = S.full_block(x[None])[0][::-1]
    got = [full.control(x)[0] for _ in range(d.n)]  # the queue ignores later states
    assert np.allclose(got, block)


@pytest.mark.parametrize("name", ("paper_si_ft", "paper_si_fxt"))
def test_lognorm1_extreme_scales(name):
    _, d = _design(name)
    rng = np.random.default_rng(11)
    X = rng.normal(size=(40, d.n)) * 10.0 ** rng.uniform(-300, 300, size=(40, 1))
    s_b, y_b = d.dil.lognorm(X, return_projection=True)
    for i, x in enumerate(X):
        s1, y1 = d.dil.lognorm1(x)
        assert np.isfinite(s1) and s1 == pytest.approx(s_b[i], rel=1e-13)
        assert np.allclose(y1, y_b[i], atol=1e-10)
        assert float(y1 @ d.P @ y1) == pytest.approx(1.0, rel=1e-9)


# ------------------------------------------------ cancellation-free quadrature form
QUAD_CASES = ("paper_si_ft", "paper_si_fxt", "paper_remark_n2", "sdp_chain4_ft",
              "sdp_nilpotent_rotated")


def _at_deff(d, S, deff, N=8, seed=1):
    """States on one homogeneous sphere where δ_eff = |μ|ρ·nh·‖x‖_d^μ equals ``deff``
    (clipped so that the states stay inside the float range)."""
    lam = np.linalg.eigvals(d.Gd).real
    coef = abs(d.mu) * d.rho * S.tau
    s = np.log(deff / coef) / d.mu
    s = float(np.clip(s, -650.0 / lam.max(), 650.0 / lam.max()))
    return d.dil.apply(np.full(N, s), _states(d, N, seed)), coef * np.exp(d.mu * s)


def _path_rtol(d, X):
    """Agreement to expect between two evaluation paths of the same float state: the norm
    of a rounded x is only defined to ~eps·cond(V)·e^{(λmax−λmin)|s|} for a non-normal
    G_d = VΛV⁻¹ (components along fast directions are tiny next to |x|)."""
    lam = np.linalg.eigvals(d.Gd).real
    s = float(np.max(np.abs(d.dil.lognorm(X))))
    base = 1e-14 * (1.0 + s)  # the root s itself is known to ~eps·|s|
    if d.dil.diagonal:
        return base
    return base * np.linalg.cond(d.dil.V) * np.exp((lam.max() - lam.min()) * s)


@pytest.mark.parametrize("name", QUAD_CASES)
def test_quadrature_form_equals_direct_formula(name):
    """Each form of ũ_h against the high-precision reference (tests/hp_reference.py, exact
    G_d, Arb) where the switching rule uses it: the quadrature at the switching δ_eff and
    at 1e-3 (and it has converged: the design's nodes vs 40), the direct formula above the
    switch. Tolerances from the conditioning κ_x of x ↦ ũ_h (hp_reference.tolerance)."""
    pytest.importorskip("flint")
    from hp_reference import Reference, tolerance

    from homdisc_cli.core.flow import ClosedLoopQuadrature

    sp, d = _design(name)
    S = Sampler(d, sp.h)
    ref = Reference(d, sp.h)
    q = S.flow.quad
    assert 0 < q.delta_switch <= q.delta_max
    fl40 = Flow(d)
    fl40.quad = ClosedLoopQuadrature(fl40, nodes=40)
    S40 = Sampler(d, sp.h, flow=fl40)
    for deff, form in ((q.delta_switch, "quad"), (1e-3, "quad"),
                       (min(0.9, 1.3 * q.delta_switch), "direct")):
        _, Y = d.dil.lognorm(_states(d, 4, 1), return_projection=True)  # ‖y‖_d = 1
        X = d.dil.apply(np.full(4, np.log(deff / (abs(d.mu) * d.rho * S.tau)) / d.mu), Y)
        s, y = d.dil.lognorm(X, return_projection=True)
        if form == "quad":
            vals = [S._block_quad(s, y)[:, -1], S40._block_quad(s, y)[:, -1]]
        else:
            assert not np.any(S._quad_rows(s))
            vals = [(S.flow.advance_from(S.tau, s, y) - X @ S.Ahn.T) @ S.Wh_inv.T[:, -1]]
        for i, x in enumerate(X):
            r = ref.u(x)
            tol = tolerance(d, ref, x, ref.kappa(x))
            for v in vals:
                assert abs(v[i] - r) <= tol * abs(r), (form, deff, v[i], r, tol)


@pytest.mark.parametrize("name", QUAD_CASES)
@pytest.mark.parametrize("deff", [1e-5, 1e-20, 1e-60])
def test_consistent_control_at_extreme_scales(name, deff):
    """Far from the scale of h (‖x‖ up to ~1e300 for μ < 0, down to ~1e-300 for μ > 0) ũ_h
    is u to O(δ_eff) (Proposition prop:approx with the dilation symmetry), finite, and the
    single-state, batch and full-scheme paths agree; the direct formula would return
    rounding noise there (it cancels terms ~δ_eff^{-(n-1)} times larger than ũ_h)."""
    import warnings

    sp, d = _design(name)
    S = Sampler(d, sp.h)
    X, deff = _at_deff(d, S, deff)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ub = S.consistent_u(X)
        u1 = np.array([S.consistent_u1(x) for x in X])
        blk = np.array([S.full_block1(x) for x in X])
        u = continuous_control(d, X)[:, 0]
    assert np.all(np.isfinite(ub)) and S._quad_rows(d.dil.lognorm(X)).all()
    tol = _path_rtol(d, X)
    if tol > 1e-6:  # non-normal G_d far out: the rounded state itself carries no more digits
        assert np.all(np.isfinite(u1)) and np.all(np.isfinite(blk))
        return
    np.testing.assert_allclose(ub, u, rtol=30 * deff + 10 * tol)
    np.testing.assert_allclose(u1, ub, rtol=tol)
    np.testing.assert_allclose(blk[:, -1], ub, rtol=tol)


@pytest.mark.parametrize("name", QUAD_CASES)
def test_flow_quadrature_form(name):
    """Far out (δ_eff = 1e-40), where the closed form of equation (15) amplifies rounding,
    the variation-of-constants quadrature of x(t+τ) gives the open-loop drift e^{Aτ}x to
    leading order, and Flow.advance takes it below the switch. (Both forms against the
    high-precision flow: tests/test_control_accuracy.py::test_flow_forms_match_reference.)"""
    import warnings

    sp, d = _design(name)
    F = Flow(d)
    tau = 3 * sp.h
    coef = abs(d.mu) * d.rho * tau
    lam = np.linalg.eigvals(d.Gd).real
    q = F.quad
    for deff in (0.5 * q.delta_switch, 1e-40):
        s = float(np.clip(np.log(deff / coef) / d.mu, -650 / lam.max(), 650 / lam.max()))
        X = d.dil.apply(np.full(8, s), _states(d, 8, 3))
        sx, y = d.dil.lognorm(X, return_projection=True)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            quad = F._advance_quad(tau, sx, y, X)
            both = F.advance(tau, X)
        assert np.all(np.isfinite(quad))
        if deff < 1e-30:
            drift = X @ expm(tau * d.A).T
            np.testing.assert_allclose(quad, drift, rtol=1e-6, atol=1e-9 * np.abs(drift).max())
        if deff < q.delta_switch:
            np.testing.assert_allclose(both, quad, rtol=0, atol=1e-14 * np.abs(quad).max())
