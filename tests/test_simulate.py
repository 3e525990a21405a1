"""Simulator, noise, metrics, ``run_simulate`` and ``homdisc simulate`` (SPEC §9, §11, §14, §16).

Issue #3 items (a) paper_si_ft settles at 4.65 / explicit chatters, (b) paper_si_fxt explicit
diverges (reported), consistent bounded for ‖x0‖ in [1e2, 1e10], (c) full = continuous closed
loop at every n-th sample vs solve_ivp, (h) seeded noise repeats; a bounded perturbation gives
a bounded residual shrinking with its amplitude.
"""

from __future__ import annotations

import functools
import json
import warnings

import numpy as np
import pytest
import yaml
from conftest import CONFIGS, chain3
from scipy.integrate import solve_ivp

from homdisc_cli.app.simulate import NOT_NILPOTENT_WARNING, compute_simulate, run_simulate
from homdisc_cli.core.control import continuous_control
from homdisc_cli.errors import SpecError
from homdisc_cli.schemes.sampling import SCHEMES, Sampler, make_scheme, zoh
from homdisc_cli.simulation.noise import PerturbationEffect, Signal
from homdisc_cli.simulation.simulate import compute_metrics, n_samples, sample_times, simulate
from homdisc_cli.spec.config import load_spec, parse_spec
from homdisc_cli.synthesis.design import design_controller


@functools.cache
def _setup(name: str):
    sp = load_spec(CONFIGS / f"{name}.yaml")
    d = design_controller(**sp.design_kwargs())
    return sp, d, Sampler(d, sp.h)


def _run(name, scheme, x0=None, t_final=None, **kw):
    sp, d, S = _setup(name)
    x0 = sp.x0_array() if x0 is None else np.asarray(x0, dtype=float)
    T = sp.simulation.t_final if t_final is None else t_final
    return simulate(d.A, d.B, sp.h, make_scheme(scheme, d, sp.h, S), x0, T, **kw)


class ZeroScheme:
    """A plant-level scheme object that is not a sampling.SingleInputScheme (u = 0)."""

    name = "zero"
    exact_flow = False

    def __init__(self, m=1):
        self.m = m

    def reset(self):
        pass

    def control(self, x):
        return np.zeros(self.m)


# ============================================================ (a) paper_si_ft
def test_ft_consistent_reaches_zero_at_4_65():
    r = _run("paper_si_ft", "consistent")
    m = r.metrics
    assert m["settling_time"] == 4.65
    assert not m["diverged"]
    nr = np.linalg.norm(r.x, axis=1)
    after = r.t >= 4.65 - 1e-12
    assert np.all(nr[after] <= 1e-9)
    assert nr[~after][-1] > 1e-9  # not settled one sample earlier
    assert np.all(np.abs(r.u[r.t[:-1] >= 4.65 - 1e-12]) <= 1e-9)  # u = 0 too
    assert m["residual_amplitude"] <= 1e-9 and m["final_norm"] <= 1e-9
    assert m["max_norm"] == pytest.approx(nr.max())
    assert r.t[-1] == 8.0 and len(r.t) == 161 and r.u.shape == (160, 1)


def test_ft_explicit_chatters():
    r = _run("paper_si_ft", "explicit")
    m = r.metrics
    assert m["settling_time"] is None and not m["diverged"]
    assert m["residual_amplitude"] > 1e-1  # ≫ 1e-3
    tail = r.t >= 0.8 * 8.0
    nr = np.linalg.norm(r.x, axis=1)
    assert nr[tail].min() > 1e-3  # it never settles
    u = r.u[tail[:-1], 0]
    assert np.count_nonzero(np.diff(np.sign(u))) >= 6  # chattering control (sign changes)
    # a longer horizon does not help
    r2 = _run("paper_si_ft", "explicit", t_final=30.0)
    assert r2.metrics["residual_amplitude"] > 1e-2


def test_ft_full_and_continuous_settle():
    full = _run("paper_si_ft", "full")
    cont = _run("paper_si_ft", "continuous")
    sp, d, _ = _setup("paper_si_ft")
    T = d.dil.norm(sp.x0_array()) ** (-d.mu) / (-d.mu * d.rho)  # continuous settling time
    assert abs(cont.metrics["settling_time"] - T) <= sp.h  # ≤ tol from the sample before T
    assert full.metrics["settling_time"] <= cont.metrics["settling_time"] + 3 * sp.h
    assert np.all(cont.x[cont.t > T] == 0)


# ============================================================ (b) paper_si_fxt
def test_fxt_explicit_diverges_and_is_reported():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = _run("paper_si_fxt", "explicit")
    m = r.metrics
    assert m["diverged"] is True
    assert m["diverged_at"] is not None and 0 < m["diverged_at"] < 10
    assert "divergence bound" in m["diverged_reason"]
    assert m["settling_time"] is None and m["residual_amplitude"] is None
    assert r.t[-1] == pytest.approx(m["diverged_at"])  # the run stopped there
    assert np.all(np.isfinite(r.x)) and np.linalg.norm(r.x[-1]) > 1e12


def test_divergence_to_overflow_is_reported_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = _run("paper_si_fxt", "explicit", divergence_bound=np.inf, t_final=10.0)
    m = r.metrics
    assert m["diverged"] and m["diverged_reason"] in ("state not finite", "control not finite")
    assert np.all(np.isfinite(r.x))
    assert m["max_norm"] is not None and np.isfinite(m["max_norm"])


@pytest.mark.parametrize("exponent", [2, 4, 6, 8, 10])
def test_fxt_consistent_bounded_for_large_x0(exponent):
    sp, d, _ = _setup("paper_si_fxt")
    x0 = np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0) * 10.0**exponent
    r = _run("paper_si_fxt", "consistent", x0=x0, divergence_bound=1e30)
    m = r.metrics
    assert not m["diverged"]
    assert m["max_norm"] <= 50 * np.linalg.norm(x0)
    # nearly fixed time: ‖x(10)‖_d ≲ (μρ·10)^{-1/μ} = 0.0256 whatever x0 is
    assert d.dil.norm(r.x[-1]) < 0.06
    assert m["final_norm"] < 0.5
    ex = _run("paper_si_fxt", "explicit", x0=x0)
    assert ex.metrics["diverged"]


# ============================================================ (c) full = continuous loop
def _ivp_closed_loop(d, x0, t_eval):
    sol = solve_ivp(lambda t, x: d.A @ x + d.B @ continuous_control(d, x),
                    (0.0, t_eval[-1]), x0, method="DOP853", t_eval=t_eval,
                    rtol=1e-12, atol=1e-14 * max(1.0, np.linalg.norm(x0)))
    assert sol.success
    return sol.y.T


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt", "paper_remark_n2"])
def test_full_scheme_equals_continuous_loop_every_n_samples(name):
    sp, d, S = _setup(name)
    x0 = sp.x0_array()
    if d.mu < 0:  # compare well before the finite settling time (ODE not Lipschitz at 0)
        T = 0.6 * d.dil.norm(x0) ** (-d.mu) / (-d.mu * d.rho)
    else:
        T = sp.simulation.t_final
    r = _run(name, "full", t_final=T)
    idx = np.arange(0, len(r.t), d.n)
    ref = _ivp_closed_loop(d, x0, r.t[idx])
    err = np.linalg.norm(r.x[idx] - ref, axis=1)
    assert np.all(err <= 1e-8 * np.maximum(np.linalg.norm(ref, axis=1), 1e-3))
    # and it is *not* the closed loop in between (the held input differs from u(x(t)))
    mid = np.setdiff1d(np.arange(len(r.t)), idx)[:5]
    ref_mid = _ivp_closed_loop(d, x0, np.concatenate([[0.0], r.t[mid]]))[1:]
    assert np.max(np.linalg.norm(r.x[mid] - ref_mid, axis=1)) > 1e-6


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt"])
def test_continuous_scheme_is_the_closed_loop(name):
    sp, d, _ = _setup(name)
    x0 = sp.x0_array()
    T = 2.0
    r = _run(name, "continuous", t_final=T, intersample=3)
    ref = _ivp_closed_loop(d, x0, r.t)
    err = np.linalg.norm(r.x - ref, axis=1)
    assert np.all(err <= 1e-8 * np.maximum(np.linalg.norm(ref, axis=1), 1e-3))
    ref_d = _ivp_closed_loop(d, x0, r.t_dense)
    assert np.allclose(r.x_dense, ref_d, rtol=1e-7, atol=1e-8 * np.linalg.norm(x0))


# ============================================================ perturbations / noise
def test_signal_sequences_are_seeded():
    a = Signal("uniform", amplitude=0.3, seed=4).sequence(50, 3, 0.1)
    b = Signal("uniform", amplitude=0.3, seed=4).sequence(50, 3, 0.1)
    c = Signal("uniform", amplitude=0.3, seed=5).sequence(50, 3, 0.1)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.abs(a).max() <= 0.3
    # prefix property: the horizon does not reshuffle the first samples
    assert np.array_equal(Signal("uniform", amplitude=0.3, seed=4).sequence(20, 3, 0.1), a[:20])
    # perturbation and measurement streams differ even with the same seed
    m = Signal("uniform", amplitude=0.3, seed=4, role=1).sequence(50, 3, 0.1)
    assert not np.array_equal(a, m)
    g = Signal("gaussian", std=1.0, seed=0).sequence(2000, 2, 0.1)
    assert np.abs(g).max() <= 3.0 and 0.8 < g.std() < 1.2
    g2 = Signal("gaussian", std=1.0, clip=0.5).sequence(100, 2, 0.1)
    assert np.abs(g2).max() <= 0.5
    s = Signal("sinusoid", amplitude=2.0, frequency=3.0, phase=0.5).sequence(10, 2, 0.1)
    assert np.allclose(s[:, 0], 2.0 * np.sin(3.0 * 0.1 * np.arange(10) + 0.5))
    assert np.array_equal(s[:, 0], s[:, 1])
    assert Signal("none").is_zero and Signal("uniform", amplitude=0.0).is_zero
    with pytest.raises(SpecError):
        Signal("pink")


@pytest.mark.parametrize(
    "sig",
    [Signal("uniform", amplitude=0.5, seed=1), Signal("sinusoid", amplitude=0.7, frequency=5.0,
                                                       phase=0.3)],
    ids=["held", "sinusoid"],
)
def test_perturbation_effect_exact(sig):
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-0.5, 0.0, -0.2]])
    h = 0.3
    taus = [0.1, 0.2]
    pe = PerturbationEffect(A, sig, h, taus)
    t = np.array([0.0, 1.3, 2.1])
    q = sig.sequence(3, 3, h)
    W = pe.effects(q, t)
    assert W.shape == (3, 3, 3)
    for k, tk in enumerate(t):
        for j, tau in enumerate([h] + taus):
            def rhs(s, y, k=k):
                return A @ y + (q[k] if sig.held else sig.sinusoid_at(s, 3))

            sol = solve_ivp(rhs, (tk, tk + tau), np.zeros(3), rtol=1e-12, atol=1e-14)
            assert np.allclose(W[k, j], sol.y[:, -1], atol=1e-12)


@pytest.mark.parametrize("kind", ["uniform", "sinusoid", "gaussian"])
def test_simulated_perturbation_matches_ode(kind):
    # with u = 0 the sampled simulation must be the exact solution of x' = Ax + q_p(t)
    sp, d, _ = _setup("paper_si_ft")
    kw = {"uniform": dict(amplitude=0.1, seed=3), "sinusoid": dict(amplitude=0.1, frequency=4.0),
          "gaussian": dict(std=0.1, seed=3)}[kind]
    sig = Signal(kind, **kw)
    h, T = 0.1, 1.0
    r = simulate(d.A, d.B, h, ZeroScheme(), sp.x0_array(), T, perturbation=sig, intersample=2)
    q = sig.sequence(n_samples(T, h), d.n, h)
    x = sp.x0_array()
    for k in range(n_samples(T, h)):
        def rhs(s, y, k=k):
            return d.A @ y + (q[k] if sig.held else sig.sinusoid_at(s, d.n))

        sol = solve_ivp(rhs, (k * h, (k + 1) * h), x, t_eval=[k * h + h / 3, k * h + 2 * h / 3,
                        (k + 1) * h], rtol=1e-12, atol=1e-14)
        assert np.allclose(r.x_dense[3 * k + 1: 3 * k + 3], sol.y[:, :2].T, atol=1e-11)
        x = sol.y[:, -1]
        assert np.allclose(r.x[k + 1], x, atol=1e-11)


@pytest.mark.parametrize("role", ["perturbation", "measurement"])
def test_same_seed_repeats_other_seed_changes(role):
    def run(seed):
        sig = Signal("uniform", amplitude=1e-2, seed=seed, role=0 if role == "perturbation" else 1)
        kw = {role: sig}
        return _run("paper_si_ft", "consistent", **kw)

    a, b, c = run(7), run(7), run(8)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u)
    assert a.metrics == b.metrics
    assert not np.array_equal(a.x, c.x)
    assert a.metrics["settling_time"] is None  # the noise keeps the state away from 0
    assert np.array_equal(a.xm[0] - a.x[0], np.zeros(3)) is (role == "perturbation")


@pytest.mark.parametrize("kind", ["uniform", "sinusoid", "gaussian"])
def test_bounded_perturbation_bounded_residual_shrinking(kind):
    res = []
    for a in (1e-2, 1e-3, 1e-4):
        kw = {"uniform": dict(amplitude=a, seed=1), "sinusoid": dict(amplitude=a, frequency=2.0),
              "gaussian": dict(std=a, seed=1)}[kind]
        r = _run("paper_si_ft", "consistent", perturbation=Signal(kind, **kw))
        assert not r.metrics["diverged"]
        res.append(r.metrics["residual_amplitude"])
    assert res[0] < 0.5  # bounded
    assert res[0] > res[1] > res[2] > 0
    assert res[2] < res[0] / 5


def test_measurement_noise_bounded_residual_shrinking():
    res = []
    for a in (1e-2, 1e-4):
        r = _run("paper_si_ft", "consistent",
                 measurement=Signal("uniform", amplitude=a, seed=2, role=1))
        res.append(r.metrics["residual_amplitude"])
    assert res[0] < 1.0 and res[1] < res[0] / 5


def test_continuous_scheme_under_perturbation_uses_ode():
    sig = Signal("uniform", amplitude=1e-3, seed=1)
    r = _run("paper_si_ft", "continuous", t_final=6.0, perturbation=sig, intersample=1)
    assert not r.metrics["diverged"] and r.metrics["settling_time"] is None
    assert 0 < r.metrics["residual_amplitude"] < 0.05
    tiny = _run("paper_si_ft", "continuous", t_final=2.0,
                perturbation=Signal("uniform", amplitude=1e-13, seed=1))
    exact = _run("paper_si_ft", "continuous", t_final=2.0)
    assert np.allclose(tiny.x, exact.x, atol=1e-8)


# ============================================================ simulator mechanics
def test_dense_points_are_exact_zoh():
    sp, d, _ = _setup("paper_si_ft")
    J = 4
    r = _run("paper_si_ft", "explicit", t_final=1.0, intersample=J)
    K = len(r.t) - 1
    assert r.t_dense.shape == (K * (J + 1) + 1,) and r.x_dense.shape == (K * (J + 1) + 1, 3)
    assert np.all(np.diff(r.t_dense) > 0)
    assert np.array_equal(r.x_dense[:: J + 1], r.x)
    for k in (0, 7, K - 1):
        for j in range(1, J + 1):
            tau = sp.h * j / (J + 1)
            Aj, Bj = zoh(d.A, d.B, tau)
            assert np.allclose(r.x_dense[k * (J + 1) + j], Aj @ r.x[k] + Bj @ r.u[k], atol=1e-13)


def test_plant_level_api_accepts_any_scheme_object():
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    r = simulate(A, B, 0.5, ZeroScheme(), [1.0, 1.0], 2.0)
    assert np.allclose(r.x[-1], [1.0 + 2.0, 1.0])  # x1 = x1(0) + t x2(0)
    assert r.name == "zero" and r.metrics["steps"] == 4


def test_sample_grid():
    assert n_samples(8.0, 0.05) == 160 and n_samples(10.0, 0.2) == 50
    assert n_samples(1.0, 0.3) == 3
    t = sample_times(160, 0.05)
    assert t[93] == 4.65 and t[-1] == 8.0


def test_compute_metrics_definitions():
    t = np.arange(11) * 1.0
    x = np.zeros((11, 2))
    x[:4, 0] = [3.0, 2.0, 1.0, 1e-3]
    x[6, 1] = 2e-9  # a late excursion above tol postpones the settling time
    m = compute_metrics(t, x, 10.0, settle_tol=1e-9)
    assert m["settling_time"] == 7.0
    assert m["max_norm"] == 3.0 and m["final_norm"] == 0.0
    assert m["residual_amplitude"] == 0.0  # samples with t ≥ 8
    x[9, 0] = 0.5
    m = compute_metrics(t, x, 10.0)
    assert m["residual_amplitude"] == 0.5 and m["settling_time"] == 10.0
    x[10, 0] = 1.0
    assert compute_metrics(t, x, 10.0)["settling_time"] is None
    assert compute_metrics(t, np.zeros((11, 2)), 10.0)["settling_time"] == 0.0
    m = compute_metrics(t[:3], x[:3], 10.0, diverged=True, diverged_at=2.0, reason="r")
    assert m["diverged"] and m["settling_time"] is None and m["residual_amplitude"] is None


def test_all_schemes_on_non_nilpotent_plant():
    sp = parse_spec(chain3(A=[[0, 1, 0], [0, 0, 1], [-1, 0, 0.5]], simulation={
        "x0": [1, 0, 0], "t_final": 6.0}))
    summary, code = run_simulate(sp, None)
    assert code == 0
    assert summary["warnings"] == [NOT_NILPOTENT_WARNING]
    assert set(summary["schemes"]) == set(SCHEMES)
    assert summary["schemes"]["consistent"]["settling_time"] is not None


def test_paper_spec_has_no_warning():
    summary, _ = run_simulate(load_spec(CONFIGS / "paper_si_ft.yaml"), None,
                              schemes=["consistent"])
    assert summary["warnings"] == []


# ============================================================ run_simulate / files
def _read_csv(p):
    lines = p.read_text().splitlines()
    return lines[0], np.loadtxt(p, delimiter=",", skiprows=1, ndmin=2)


def test_run_simulate_writes_outputs(tmp_path):
    sp = load_spec(CONFIGS / "paper_si_ft.yaml")
    out = tmp_path / "out"
    summary, code = run_simulate(sp, out, explicit_vs_consistent=True, intersample=2)
    assert code == 0
    names = sorted(p.name for p in out.iterdir() if p.name != ".homdisc-manifest.json")
    assert names == sorted(["comparison.png", "summary.json", "trajectory_explicit.csv",
                            "trajectory_consistent.csv", "trajectory_explicit_dense.csv",
                            "trajectory_consistent_dense.csv"])
    js = json.loads((out / "summary.json").read_text())
    assert js["name"] == "paper-si-ft" and js["h"] == 0.05
    assert list(js["schemes"]) == ["explicit", "consistent"]
    for m in js["schemes"].values():
        for key in ("settling_time", "final_norm", "max_norm", "residual_amplitude", "diverged",
                    "diverged_at"):
            assert key in m
    assert js["schemes"]["consistent"]["settling_time"] == 4.65
    assert js["schemes"]["explicit"]["settling_time"] is None
    assert "warnings" in js and js["warnings"] == []
    header, data = _read_csv(out / "trajectory_consistent.csv")
    assert header == "t,x1,x2,x3,u1"
    assert data.shape == (161, 5)
    assert data[93, 0] == 4.65 and np.all(np.abs(data[93:, 1:]) <= 1e-9)
    assert data[-1, 4] == data[-2, 4]  # the last input is repeated on the final row
    header, dense = _read_csv(out / "trajectory_consistent_dense.csv")
    assert header == "t,x1,x2,x3" and dense.shape == (160 * 3 + 1, 4)
    assert (out / "comparison.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_simulate_repeats_bit_for_bit(tmp_path):
    spec = chain3(noise={"perturbation": {"kind": "uniform", "amplitude": 0.01, "seed": 1},
                         "measurement": {"kind": "gaussian", "std": 0.001, "seed": 2}},
                  simulation={"x0": [1, -1, 0], "t_final": 4.0, "schemes": ["consistent",
                                                                            "explicit"]})
    spec["design"] = yaml.safe_load((CONFIGS / "paper_si_ft.yaml").read_text())["design"]
    sp = parse_spec(spec)
    run_simulate(sp, tmp_path / "a")
    run_simulate(sp, tmp_path / "b")
    for f in ("summary.json", "trajectory_consistent.csv", "trajectory_explicit.csv"):
        assert (tmp_path / "a" / f).read_bytes() == (tmp_path / "b" / f).read_bytes()
    spec["noise"]["perturbation"]["seed"] = 9
    run_simulate(parse_spec(spec), tmp_path / "c")
    assert (tmp_path / "a" / "trajectory_consistent.csv").read_bytes() != (
        tmp_path / "c" / "trajectory_consistent.csv").read_bytes()
    js = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert js["noise"]["perturbation"] == {"kind": "uniform", "amplitude": 0.01, "seed": 1}


def test_run_simulate_divergence_exit_code_and_pdf(tmp_path):
    sp = load_spec(CONFIGS / "paper_si_fxt.yaml")
    summary, code = run_simulate(sp, tmp_path / "o", fmt="pdf", schemes=["explicit", "consistent"])
    assert code == 0 and summary["schemes"]["explicit"]["diverged"] is True
    assert (tmp_path / "o" / "comparison.pdf").read_bytes()[:5] == b"%PDF-"
    summary, code = run_simulate(sp, tmp_path / "p", fail_on_divergence=True,
                                 schemes=["consistent"])
    assert code == 0
    summary, code = run_simulate(sp, tmp_path / "q", fail_on_divergence=True,
                                 schemes=["explicit"])
    assert code == 1 and (tmp_path / "q" / "summary.json").exists()


@pytest.mark.parametrize(
    "kwargs, text",
    [
        ({"schemes": ["implicit"]}, "unknown scheme 'implicit'"),
        ({"fmt": "svg"}, "fmt:"),  # the app layer names its parameters, the CLI its flags
        ({"t_final": 0.01}, "t_final:"),
        ({"intersample": -1}, "intersample:"),
    ],
)
def test_run_simulate_bad_input_writes_nothing(tmp_path, kwargs, text):
    sp = load_spec(CONFIGS / "paper_si_ft.yaml")
    with pytest.raises(SpecError, match=text.replace("(", r"\(")):
        run_simulate(sp, tmp_path / "o", **kwargs)
    assert not (tmp_path / "o").exists()


def test_compute_simulate_scheme_selection_and_t_final():
    sp = load_spec(CONFIGS / "paper_si_ft.yaml")
    run = compute_simulate(sp, schemes=["full", "explicit"], explicit_vs_consistent=True,
                           t_final=1.0)
    assert list(run.results) == ["explicit", "consistent", "full"]
    assert all(r.t[-1] == 1.0 for r in run.results.values())
    assert run.summary["t_final"] == 1.0


def test_run_simulate_multi_input_cascade():
    sp = load_spec(CONFIGS / "paper_cascade.yaml")
    summary, code = run_simulate(sp, None, schemes=["consistent"])
    m = summary["schemes"]["consistent"]
    assert code == 0 and m["settling_time"] is not None
    blocks = m["blocks"]
    assert len(blocks) == 2
    assert blocks[1]["settling_time"] < blocks[0]["settling_time"]  # block 2 first (SPEC §16)


# ============================================================ CLI
def test_cli_explicit_vs_consistent(cli, tmp_path):
    out = tmp_path / "out"
    res = cli("simulate", CONFIGS / "paper_si_ft.yaml", "--explicit-vs-consistent", "-o", out)
    assert res.exit_code == 0, res.stdout + res.stderr
    js = json.loads((out / "summary.json").read_text())
    assert js["schemes"]["consistent"]["settling_time"] == 4.65
    assert (out / "comparison.png").stat().st_size > 10_000
    assert "consistent" in res.stdout and "4.65" in res.stdout
    assert res.stderr == ""


def test_cli_fail_on_divergence(cli, tmp_path):
    res = cli("simulate", CONFIGS / "paper_si_fxt.yaml", "-o", tmp_path / "a",
              "--explicit-vs-consistent")
    assert res.exit_code == 0
    res = cli("simulate", CONFIGS / "paper_si_fxt.yaml", "-o", tmp_path / "b",
              "--explicit-vs-consistent", "--fail-on-divergence", "--format", "pdf",
              "--t-final", "2", "--intersample", "2")
    assert res.exit_code == 1
    assert "diverged: explicit" in res.stderr
    js = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert js["t_final"] == 2.0 and js["intersample"] == 2
    assert (tmp_path / "b" / "comparison.pdf").exists()


def test_cli_scheme_option_and_bad_input(cli, tmp_path):
    res = cli("simulate", CONFIGS / "paper_si_ft.yaml", "-o", tmp_path / "a", "--scheme",
              "full", "--scheme", "semi_implicit")
    assert res.exit_code == 0
    assert sorted(json.loads((tmp_path / "a" / "summary.json").read_text())["schemes"]) == [
        "full", "semi_implicit"]
    res = cli("simulate", CONFIGS / "paper_si_ft.yaml", "-o", tmp_path / "b", "--scheme", "nope")
    assert res.exit_code == 2 and "unknown scheme 'nope'" in res.stderr
    assert not (tmp_path / "b").exists()
    res = cli("simulate", CONFIGS / "paper_si_ft.yaml", "-o", tmp_path / "c", "--format", "gif")
    assert res.exit_code == 2 and "--format" in res.stderr


def test_cli_warns_for_non_nilpotent(cli, write_spec, tmp_path):
    p = write_spec(chain3(A=[[0, 1, 0], [0, 0, 1], [-1, 0, 0.5]],
                          simulation={"x0": [1, 0, 0], "t_final": 2.0,
                                      "schemes": ["consistent"]}))
    res = cli("simulate", p, "-o", tmp_path / "o")
    assert res.exit_code == 0
    assert "warning: A is not nilpotent" in res.stderr
    js = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert js["warnings"] == [NOT_NILPOTENT_WARNING]


def test_run_simulate_from_exact_zero(tmp_path):
    """x0 = 0 (the equilibrium): every scheme stays at 0, settles at t = 0, and the figure
    is drawn without warnings (no flat or empty log axis)."""
    import warnings

    sp = load_spec(CONFIGS / "paper_si_ft.yaml")
    sp.simulation.x0 = [0.0, 0.0, 0.0]
    sp.simulation.t_final = 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary, code = run_simulate(sp, tmp_path / "o")
    assert code == 0 and (tmp_path / "o" / "comparison.png").stat().st_size > 0
    for m in summary["schemes"].values():
        assert m["settling_time"] == 0 and m["max_norm"] == 0 and not m["diverged"]


@pytest.mark.parametrize("scale", [1e100, 1e300])
def test_finite_time_from_huge_states_reported_not_nan(scale):
    """μ < 0 from ‖x0‖ ~ 1e300: the consistent, full and continuous loops stay finite, do
    not report a divergence and do not grow (far out the state drifts on a slow time scale);
    no RuntimeWarning on the way."""
    import warnings

    sp = load_spec(CONFIGS / "paper_si_ft.yaml")
    sp.simulation.x0 = [scale, -scale, 0.0]
    sp.simulation.t_final = 1.0
    sp.simulation.divergence_bound = 1e305
    sp.simulation.schemes = ["consistent", "full", "continuous"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        summary, code = run_simulate(sp, None)
    assert code == 0
    for name, m in summary["schemes"].items():
        assert not m["diverged"], name
        assert np.isfinite(m["final_norm"]) and m["final_norm"] <= m["max_norm"] <= 1.5 * scale
