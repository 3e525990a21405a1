"""python-control both ways: StateSpace plants in (continuous only), controllers out.

The python-control loops are independent of homdisc's simulator: the plant is discretized
by ``control.c2d`` (its own zero-order hold) and propagated by
``control.input_output_response``; only the controller's evaluation is shared. Tolerances:
the two zero-order holds agree to a few ulps of ‖A_h‖, ‖B_h‖ and the consistent loop
contracts, so the trajectories agree to ~K·κ·ε (κ ≲ 1e2 the control's condition number,
K = 160 samples): 1e-10 relative leaves a margin of ~30; after the finite-time loop
reached 0 the states are rounding residue at the trajectory's scale (absolute 1e-12·max).
"""

from __future__ import annotations

import numpy as np
import pytest

ct = pytest.importorskip("control")

from conftest import CONFIGS, multi  # noqa: E402

import homdisc_cli as hd  # noqa: E402
from homdisc_cli.errors import DesignError, SpecError  # noqa: E402
from homdisc_cli.schemes.sampling import make_scheme  # noqa: E402
from homdisc_cli.simulation.montecarlo import simulate_runs  # noqa: E402
from homdisc_cli.simulation.simulate import simulate as simulate_plant  # noqa: E402

FT = CONFIGS / "paper_si_ft.yaml"


def _loop(d, h, x_names, u_names, ctrl):
    n = d.n
    P = ct.c2d(ct.ss(d.A, d.B, np.eye(n), np.zeros((n, d.m))), h, "zoh")
    P = ct.ss(P.A, P.B, P.C, P.D, dt=h, inputs=u_names, outputs=x_names, name="plant")
    return ct.interconnect([P, ctrl], inplist=[], outlist=x_names)


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12 * np.max(np.abs(b)))


def test_discrete_state_space_is_refused():
    sys = ct.ss(np.diag([1.0, 1.0], 1), [[0], [0], [1]], np.eye(3), 0)
    with pytest.raises(SpecError, match="dt"):
        hd.design(ct.c2d(sys, 0.02), mu=-0.25, rho=1.0)
    d1 = hd.design(sys, mu=-0.25, rho=1.0)
    d2 = hd.design(sys.A, sys.B, mu=-0.25, rho=1.0)
    np.testing.assert_array_equal(d1.K, d2.K)


def test_sampled_loop_reproduces_simulate():
    s = hd.load_spec(FT)
    d = hd.design(FT)
    h = s.h
    ctrl = hd.to_control(d, h)
    assert ctrl.dt == h and ctrl.ninputs == 3 and ctrl.noutputs == 1
    loop = _loop(d, h, ["x1", "x2", "x3"], ["u1"], ctrl)
    K = 160
    r = ct.input_output_response(loop, np.arange(K + 1) * h, 0, X0=s.x0_array())
    ref = simulate_plant(d.A, d.B, h, make_scheme("consistent", d, h), s.x0_array(), K * h)
    _close(r.outputs.T, ref.x)
    assert np.max(np.abs(r.outputs[:, -1])) <= 1e-9  # settled, as homdisc says


def test_continuous_controller_with_an_ode_solver():
    s = hd.load_spec(FT)
    d = hd.design(FT)
    ctrl = hd.to_control(d)
    assert ctrl.dt == 0
    plant = ct.ss(d.A, d.B, np.eye(3), 0, inputs="u1", outputs=["x1", "x2", "x3"])
    loop = ct.interconnect([plant, ctrl], inplist=[], outlist=["x1", "x2", "x3"])
    T = np.array([0.0, 1.0, 2.0, 3.0])
    r = ct.input_output_response(loop, T, 0, X0=s.x0_array(),
                                 solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-13})
    cs = make_scheme("continuous", d, s.h)
    exact = np.array([s.x0_array()] + [cs.advance(t, s.x0_array()) for t in T[1:]])
    # DOP/RK45 at rtol 1e-11 on a smooth stretch (before the finite-time instant 4.65)
    np.testing.assert_allclose(r.outputs.T, exact, rtol=1e-7, atol=1e-9)


def test_only_static_schemes_and_positive_h():
    d = hd.design(FT)
    with pytest.raises(DesignError, match="full"):
        hd.to_control(d, 0.05, scheme="full")
    with pytest.raises(DesignError, match="h"):
        hd.to_control(d, -1.0)


def test_multi_input_sampled_loop():
    md = hd.design(multi())
    h = 0.05
    ctrl = hd.to_control(md, h)
    xs = [f"x{i + 1}" for i in range(md.n)]
    loop = _loop(md, h, xs, ["u1", "u2"], ctrl)
    x0 = np.array([1, -1, 0, 1, 0], dtype=float)
    r = ct.input_output_response(loop, np.arange(161) * h, 0, X0=x0)
    sc = hd.make_multi_scheme("consistent", md, h)
    ref = simulate_runs(md.A, md.B, h, sc, x0[None], 8.0)
    _close(np.linalg.norm(r.outputs, axis=0), ref.norms[:, 0])
