"""Continuous closed loop of eq:hom_control integrated by scipy: eq:LF and settling time."""

import numpy as np
import pytest
from conftest import X_FT, X_FXT, Y_FT, Y_FXT
from scipy.integrate import solve_ivp

from homdisc_cli.core.control import continuous_control, gain_matrix
from homdisc_cli.synthesis.design import design_controller

A3 = np.diag([1.0, 1.0], 1)
B3 = np.array([[0.0], [0.0], [1.0]])


def closed_loop(d):
    return lambda t, x: d.A @ x + d.B @ continuous_control(d, x)


@pytest.mark.parametrize(
    "mu, X, Y, x0",
    [
        (-0.25, X_FT, Y_FT, [1.0, -1.0, 0.0]),
        (0.25, X_FXT, Y_FXT, [110.0, -110.0, 0.0]),
        (-0.6, None, None, [0.5, 2.0, -1.0]),
    ],
)
def test_norm_law(mu, X, Y, x0):
    """‖x(t)‖_d^{−μ} = ‖x0‖_d^{−μ} + μρt (consequence of eq:LF)."""
    d = design_controller(A3, B3, mu, 1.0, X=X, Y=Y)
    x0 = np.array(x0)
    r0 = d.dil.norm(x0)
    T = r0 ** (-mu) / (-mu) if mu < 0 else 3.0
    ts = np.linspace(0, 0.9 * T, 12)
    sol = solve_ivp(closed_loop(d), [0, ts[-1]], x0, t_eval=ts, rtol=1e-11, atol=1e-13,
                    method="DOP853")
    r = d.dil.norm(sol.y.T)
    np.testing.assert_allclose(r ** (-mu), r0 ** (-mu) + mu * d.rho * ts, rtol=1e-7)


def test_settling_time_finite_time():
    """μ < 0: ‖x(t)‖_d → 0 as t → T(x0) = ‖x0‖_d^{−μ}/(−μρ), and it is not small before."""
    mu, rho = -0.5, 2.0
    d = design_controller(A3, B3, mu, rho)
    x0 = np.array([1.0, -1.0, 0.5])
    r0 = d.dil.norm(x0)
    T = r0 ** (-mu) / (-mu * rho)
    ts = np.array([0.5, 0.9, 0.99, 0.999]) * T
    sol = solve_ivp(closed_loop(d), [0, ts[-1]], x0, t_eval=ts, rtol=1e-10, atol=1e-15,
                    method="DOP853")
    r = d.dil.norm(sol.y.T)
    np.testing.assert_allclose(r, (r0 ** (-mu) + mu * rho * ts) ** (-1 / mu), rtol=1e-5)
    assert r[-1] < 1e-5 * r0 and r[0] > 0.2 * r0


def test_control_homogeneity_and_zero():
    """u(d(s)x) = e^{(1+μ)s} u(x) (degree 1+μ, thm:hom_control item 5) and u(0) = 0."""
    d = design_controller(A3, B3, -0.25, 1.0, X=X_FT, Y=Y_FT)
    x = np.array([0.3, -1.2, 2.0])
    for s in (-4.0, 0.5, 3.0):
        np.testing.assert_allclose(continuous_control(d, d.dil.apply(s, x)),
                                   np.exp((1 + d.mu) * s) * continuous_control(d, x), rtol=1e-10)
    assert np.all(continuous_control(d, np.zeros(3)) == 0.0)
    Kx = gain_matrix(d, x)
    np.testing.assert_allclose(Kx @ x, continuous_control(d, x), rtol=1e-12)
    U = continuous_control(d, np.array([x, 2 * x, np.zeros(3)]))
    assert U.shape == (3, 1) and U[2, 0] == 0.0
