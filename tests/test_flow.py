"""Closed-form flow of the continuous closed loop (Corollary 1) against an ODE solver."""

import numpy as np
import pytest
from conftest import CONFIGS
from scipy.integrate import solve_ivp

from homdisc_cli.core.control import continuous_control
from homdisc_cli.core.flow import Flow
from homdisc_cli.spec.config import load_spec
from homdisc_cli.synthesis.design import design_controller


def _design(name: str):
    return design_controller(**load_spec(CONFIGS / f"{name}.yaml").design_kwargs())


@pytest.fixture(scope="module", params=["paper_si_ft", "paper_si_fxt", "sdp_chain4_ft"])
def case(request):
    d = _design(request.param)
    return d, Flow(d)


def _ode(d, x0, tau, scale=1.0):
    """x(τ) of x' = Ax + Bu(x) by DOP853 (tolerances relative to the state's scale)."""
    def rhs(_t, x):
        return d.A @ x + d.B @ continuous_control(d, x)

    sol = solve_ivp(rhs, (0.0, tau), x0, method="DOP853", rtol=1e-12, atol=1e-14 * scale)
    assert sol.success
    return sol.y[:, -1]


def _unit_states(d, N, seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(N, d.n))
    return d.dil.lognorm(X, return_projection=True)[1]  # ‖y‖_d = 1


def test_flow_matches_ode_solver(case):
    """x(t+τ) = Q_τ(‖x‖_d)x equals the numerically integrated closed loop."""
    d, fl = case
    X = 0.8 * _unit_states(d, 4, seed=1)
    tau = 0.3
    got = fl.advance(tau, X)
    for x, g in zip(X, got, strict=True):
        ref = _ode(d, x, tau)
        np.testing.assert_allclose(g, ref, rtol=1e-7, atol=1e-9)


def test_flow_quadrature_path_matches_ode_solver(case):
    """Far from the time scale of τ (δ_eff below the switch) the flow takes the
    quadrature form; it still equals the integrated closed loop."""
    d, fl = case
    tau = 0.2
    q = fl.quad
    assert q is not None
    deff = 0.5 * q.delta_switch
    s = np.log(deff / (abs(d.mu) * d.rho * tau)) / d.mu
    X = d.dil.apply(np.full(3, s), _unit_states(d, 3, seed=2))
    assert np.all(fl.quad_rows(tau, d.dil.lognorm(X)))
    got = fl.advance(tau, X)
    for x, g in zip(X, got, strict=True):
        scale = float(np.abs(x).max())
        ref = _ode(d, x, tau, scale)
        np.testing.assert_allclose(g, ref, rtol=1e-7, atol=1e-9 * scale)


def test_semigroup_and_single_state_path(case):
    """Q_{τ1+τ2} = Q_{τ2}∘Q_{τ1} along trajectories; advance1 = advance."""
    d, fl = case
    X = _unit_states(d, 5, seed=3) * np.array([[0.1], [0.5], [1.0], [3.0], [20.0]])
    two = fl.advance(0.25, fl.advance(0.15, X))
    np.testing.assert_allclose(fl.advance(0.4, X), two, rtol=1e-9, atol=1e-12)
    one = np.array([fl.advance1(0.4, x) for x in X])
    np.testing.assert_allclose(one, fl.advance(0.4, X), rtol=1e-11, atol=1e-14)


def test_finite_time_reaches_origin():
    """μ < 0: Q_τ(r) = 0 once τ ≥ r^{−μ}/(|μ|ρ) (the settling time of Corollary 1)."""
    d = _design("paper_si_ft")
    fl = Flow(d)
    x = _unit_states(d, 1, seed=4)[0]
    T = 1.0 / (abs(d.mu) * d.rho)  # settling time from ‖x‖_d = 1
    assert np.all(fl.advance(1.01 * T, x) == 0.0)
    assert np.linalg.norm(fl.advance(0.9 * T, x)) > 0
