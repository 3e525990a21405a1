"""Plants whose A is not nilpotent (issue 19): the DC motor and an inverted pendulum.

Independent checks: the settling-time formula for the deadbeat radius, a step-by-step
simulation of the real sampled plant for the deadbeat claim, solve_ivp of the continuous
loop x' = Ax + B(K0x + K(x)) against the full scheme, and the C export against Python.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIGS
from scipy.integrate import solve_ivp

from homdisc_cli import load_spec
from homdisc_cli.certificate.general import certify_general, deadbeat_radius
from homdisc_cli.core.control import continuous_control1
from homdisc_cli.core.homogeneity import settling_time
from homdisc_cli.errors import HomdiscError, SpecError
from homdisc_cli.export.verify import COND_FACTOR
from homdisc_cli.schemes.sampling import Sampler, make_scheme, zoh
from homdisc_cli.simulation.simulate import simulate
from homdisc_cli.synthesis.design import design_controller

EPS = np.finfo(float).eps

DC_A = [[0, 1, 0], [0, -0.1, 2], [0, -0.5, -8]]
DC_B = [[0], [0], [4]]
PEND_A = [[0, 1], [9.81, 0]]
PEND_B = [[0], [1]]


def _spec(name, A, B, mu, rho, x0, **certify):
    from homdisc_cli.spec.config import parse_spec

    data = {"name": name, "A": A, "B": B, "mu": mu, "rho": rho, "h": 0.02,
            "simulation": {"x0": x0, "t_final": 4.0},
            "certify": {"delta_points": 30, "sphere_points": 200, "k_max": 4, **certify}}
    return parse_spec(data)


CASES = {
    "dc_ft": (DC_A, DC_B, -0.5, 1.0, [1, 0, 0]),
    "dc_fxt": (DC_A, DC_B, 0.2, 1.0, [1, 0, 0]),
    "pendulum_ft": (PEND_A, PEND_B, -0.2, 5.0, [0.3, 0]),
    # cart-pole linearized at the top (M = 1, m = 0.1, l = 0.5): 4 states, unstable
    "cartpole_ft": ([[0, 1, 0, 0], [0, 0, -0.981, 0], [0, 0, 0, 1], [0, 0, 21.582, 0]],
                    [[0], [1], [0], [-2]], -0.2, 5.0, [0.1, 0, 0.1, 0]),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    A, B, mu, rho, x0 = CASES[request.param]
    spec = _spec(request.param, A, B, mu, rho, x0)
    d = design_controller(**spec.design_kwargs())
    return request.param, spec, d


def test_design_is_not_nilpotent_but_A0_is(case):
    _, _spec_, d = case
    assert not d.nilpotent
    A0 = d.A + d.B @ d.K0
    assert np.linalg.norm(np.linalg.matrix_power(A0, d.n)) <= 1e-9 * max(
        1.0, np.linalg.norm(A0)) ** d.n


def test_certify_holds_at_h_on_the_default_range(case):
    from homdisc_cli.app.certify import run_certify

    name, spec, d = case
    run = run_certify(spec, None, progress=False)
    cert = run.certificate
    assert run.exit_code == 0, cert["verdict"]
    assert cert["plant"] == "general" and cert["holds"]
    r = float(d.dil.norm(spec.x0_array()))
    assert cert["radius_range"] == pytest.approx([1e-6 * r, 1e6 * r], rel=1e-12)
    assert cert["kstar"]["found"] is not None and cert["kstar"]["worst"] < 1
    assert cert["kstar"]["refined"]["worst"] < 1
    if d.mu < 0:
        db = cert["deadbeat"]
        assert db["r1"] <= db["r0"]
        assert db["r1_closed_form"] <= db["r1"] * (1 + 1e-9)
        assert cert["grid"]["r_min"] == pytest.approx(min(db["r1"], cert["grid"]["r_max"]))
    else:
        assert cert["deadbeat"] is None


def test_deadbeat_radius_is_the_settling_radius():
    """r0 is where the continuous loop's settling time ‖x‖_d^{-μ}/(|μ|ρ) equals nh."""
    for mu, rho, n, h in ((-0.5, 1.0, 3, 0.02), (-0.2, 5.0, 2, 0.02), (-1.0, 0.3, 4, 0.1)):
        r0 = deadbeat_radius(mu, rho, n, h)
        assert settling_time(r0, mu, rho) == pytest.approx(n * h, rel=1e-12)


def test_deadbeat_claim_by_simulation(case):
    """States with ‖x‖_d ≤ r1 reach 0 after exactly n samples of the real sampled plant
    (each step is x⁺ = F_h x and stays in the ball; x_n is F_hⁿx_0, zero up to the computed
    ‖F_hⁿ‖ and rounding); a state with ‖x‖_d = 50 r0 does not."""
    _, spec, d = case
    if d.mu > 0:
        pytest.skip("no deadbeat ball for mu > 0")
    h, n, dil = spec.h, d.n, d.dil
    c = certify_general(d, h, x0=spec.x0_array(), radius_points=4, sphere_points=8, k_max=1,
                        refine=False)
    r1, r0 = c.deadbeat["r1"], c.deadbeat["r0"]
    res = c.F_nilpotency_residual  # ‖F_hⁿ‖ (P-induced) of the computed F_h
    Ah, Bh = zoh(d.A, d.B, h)
    S = Sampler(d, h)
    sch = make_scheme("consistent", d, h, S)
    rng = np.random.default_rng(5)
    for _ in range(20):
        v = rng.normal(size=n)
        x = dil.apply(math.log(0.999 * r1), v / dil.pnorm(v))
        x0 = x
        assert float(dil.norm(x)) <= r1
        # rounding of a step: a small multiple of eps·‖F_h‖·‖x‖; introduced at step j it is
        # carried by F_h^{n−1−j}
        Fn = [float(dil.opnorm(np.linalg.matrix_power(S.Fh, j))) for j in range(n + 1)]
        bound = 2.0 * res * dil.pnorm(x0)
        for k in range(n):
            xn = Ah @ x + Bh @ sch.control(x)
            err = 1e3 * EPS * Fn[1] * dil.pnorm(x)
            assert dil.pnorm(xn - S.Fh @ x) <= err  # the deadbeat step of the real plant
            bound += Fn[n - 1 - k] * err
            x = xn
            assert float(dil.norm(x)) <= r0 * (1 + 1e-9)  # stays in the deadbeat ball
        assert dil.pnorm(x) <= bound
        assert dil.pnorm(x) <= 1e-6 * dil.pnorm(x0)
    x = dil.apply(math.log(50 * r0), np.eye(n)[0] / dil.pnorm(np.eye(n)[0]))
    x0n = dil.pnorm(x)
    for _k in range(n):
        x = Ah @ x + Bh @ sch.control(x)
    assert dil.pnorm(x) > 1e-6 * x0n


def test_full_scheme_matches_the_continuous_loop(case):
    """The full scheme's x at t = knh equals solve_ivp of x' = Ax + B(K0x + K(x))."""
    _, spec, d = case
    h, n = spec.h, d.n
    x0 = spec.x0_array()
    r = simulate(d.A, d.B, h, make_scheme("full", d, h), x0, 1.0)
    T = settling_time(float(d.dil.norm(x0)), d.mu, d.rho) if d.mu < 0 else math.inf
    ks = [k for k in range(0, r.t.size, n) if r.t[k] <= 0.8 * min(T, 1.0)]
    assert len(ks) >= 5

    def f(_t, x):
        return d.A @ x + d.B @ continuous_control1(d, x)

    sol = solve_ivp(f, (0.0, r.t[ks[-1]]), x0, method="DOP853", rtol=1e-12, atol=1e-14,
                    t_eval=r.t[ks], dense_output=False)
    assert sol.success
    X = sol.y.T
    err = np.abs(r.x[ks] - X).max(axis=1) / np.abs(X).max(axis=1)
    assert err.max() <= 1e-8, err.max()


def test_consistent_settles_explicit_chatters():
    for name in ("dc_ft", "pendulum_ft"):
        A, B, mu, rho, x0 = CASES[name]
        spec = _spec(name, A, B, mu, rho, x0)
        d = design_controller(**spec.design_kwargs())
        res = {s: simulate(d.A, d.B, spec.h, make_scheme(s, d, spec.h), spec.x0_array(), 6.0)
               for s in ("consistent", "explicit")}
        assert res["consistent"].metrics["residual_amplitude"] < 1e-9
        assert res["consistent"].metrics["settling_time"] is not None
        assert res["explicit"].metrics["residual_amplitude"] > 1e-6


def test_unstable_plant_fails_where_it_should():
    """Pendulum with mu = -0.5, rho = 1: large states are slow (mu < 0), the plant is not;
    the decrease fails above ‖x‖_d ≈ 1e3, so the default range does not hold, a range
    up to 100 does."""
    from homdisc_cli.app.certify import run_certify

    spec = _spec("p", PEND_A, PEND_B, -0.5, 1.0, [0.3, 0], k_max=6)
    run = run_certify(spec, None, progress=False)
    assert run.exit_code == 1 and not run.certificate["holds"]
    spec = _spec("p", PEND_A, PEND_B, -0.5, 1.0, [0.3, 0], k_max=30, radius_range=[1e-6, 100])
    run = run_certify(spec, None, progress=False)
    assert run.exit_code == 0, run.certificate["verdict"]
    assert run.certificate["radius_range"] == [1e-6, 100]


def test_ratio_after_agrees_with_the_sampler():
    A, B, mu, rho, x0 = CASES["dc_ft"]
    spec = _spec("dc", A, B, mu, rho, x0)
    d = design_controller(**spec.design_kwargs())
    S = Sampler(d, spec.h)
    from homdisc_cli.certificate.general import ratio_after

    x = np.array([0.3, -1.0, 2.0])
    y = x
    for _ in range(3):
        y = S.z(y)
    assert ratio_after(S, x, 3) == pytest.approx(float(d.dil.norm(y) / d.dil.norm(x)),
                                                 rel=1e-13)


@pytest.mark.parametrize("bad, text", [
    ([1.0], "two numbers"),
    ([0.0, 1.0], "0 < lo < hi"),
    ([2.0, 1.0], "0 < lo < hi"),
    ([1.0, float("inf")], "finite"),
])
def test_radius_range_validation(bad, text):
    with pytest.raises(SpecError, match="radius_range") as ei:
        _spec("x", DC_A, DC_B, -0.5, 1.0, [1, 0, 0], radius_range=bad)
    assert text in str(ei.value)


def test_tune_refuses_a_non_nilpotent_plant(tmp_path):
    from homdisc_cli.app.tune import compute_tune

    spec = _spec("x", DC_A, DC_B, -0.5, 1.0, [1, 0, 0])
    with pytest.raises(HomdiscError, match="nilpotent"):
        compute_tune(spec)


def test_shipped_configs_are_non_nilpotent():
    for f in ("dc_motor_ft", "dc_motor_fxt", "pendulum_ft"):
        spec = load_spec(CONFIGS / f"{f}.yaml")
        assert not design_controller(**spec.design_kwargs()).nilpotent


@pytest.mark.parametrize("mu", [-0.5, 0.2])
def test_export_verify_passes(mu, tmp_path):
    from homdisc_cli.export.app import compute_export
    from homdisc_cli.export.verify import find_compiler

    if find_compiler() is None:
        pytest.skip("no C compiler")
    spec = _spec("dc", DC_A, DC_B, mu, 1.0, [1, 0, 0])
    run = compute_export(spec, verify=True, states=2000, timing=False)
    rep = run.verify
    assert rep.passed, rep.to_dict()
    c = rep.comparison
    # every state with a finite u is compared, to max(tolerance, COND_FACTOR·ε·κ)
    assert c["max_error_ratio"] <= 1.0
    assert c["compared"] + c["overflow_both"] == c["states"]
    assert rep.closed_loop["same"]


# ----------------------------------------------------------------- against Arb
#: multiple of ε·κ_f·(1 + |s|·λ_max) allowed for one evaluation of a general plant (see the
#: test below); export --verify allows twice that between the C and the Python code
GENERAL_TOL_FACTOR = COND_FACTOR / 2


@pytest.mark.parametrize("cfg, lo, hi", [("pendulum_ft", -300, 300),
                                         ("dc_motor_ft", -300, 300),
                                         ("dc_motor_fxt", -300, 300)])
def test_consistent_control_of_a_general_plant_against_arb(cfg, lo, hi):
    """ũ_h of a plant whose A is not nilpotent (no quadrature form: the direct formula
    everywhere), single-state and batched paths, against the Arb reference
    (tests/hp_reference.py) from ‖x‖ = 10^lo to 10^hi (the DC motor's G_d is not
    diagonal: far out, this needs the Taylor form of e^{Ãŝ} with Ã itself).

    The direct formula subtracts e_nᵀW_h⁻¹A_hⁿx from e_nᵀW_h⁻¹Q_{nh}x: its cancellation
    factor κ_f = (|e_nᵀW_h⁻¹||Q x| + |e_nᵀW_h⁻¹A_hⁿ||x|)/|ũ| multiplies the rounding
    of both terms, and the double s = ln‖x‖_d carries an absolute error ε|s| that the
    dilation turns into a relative one of up to λ_max·ε|s|: the bound is
    16·ε·κ_f·(1 + |s|λ_max) on top of the reference's own tolerance. Before the O(ŝ) part
    of e^{Ãŝ} and ln(1 − δ_eff) were evaluated in relative precision, errors reached 1e35
    at ‖x‖ = 1e250 on the pendulum and 1e135 at 1e150 on the DC motor (1.6e-7 already at 1e6)."""
    pytest.importorskip("flint")
    from hp_reference import Reference, tolerance

    spec = load_spec(CONFIGS / f"{cfg}.yaml")
    d = design_controller(**spec.design_kwargs())
    S = Sampler(d, spec.h)
    R = Reference(d, spec.h)
    rng = np.random.default_rng(11)
    eps = float(np.finfo(float).eps)
    lam = float(np.max(np.abs(np.real(d.dil.lam))))
    X = []
    for e in np.linspace(lo, hi, 13):
        v = rng.standard_normal(d.n)
        X.append(v / np.abs(v).max() * 10.0 ** e)
    X = np.array(X)
    U_batch = np.asarray(S.consistent_u(X), dtype=float).reshape(len(X), -1)[:, -1]
    for x, ub in zip(X, U_batch, strict=True):
        r = R.u(x)
        qx = S.Qx(x)
        kf = float((np.abs(S.wn) @ np.abs(qx) + np.abs(S.wnAhn) @ np.abs(x)) / abs(r))
        s = abs(float(d.dil.lognorm(x[None])[0]))
        tol = tolerance(d, R, x, R.kappa(x)) + GENERAL_TOL_FACTOR * eps * kf * (1.0 + s * lam)
        for u in (S.consistent_u1(x), ub):
            assert abs(u - r) <= tol * abs(r), (cfg, float(np.abs(x).max()), u, r, tol)
