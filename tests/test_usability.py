"""Issue 11 (usability): the Python API at the package top, homogeneity relations for h and
x0, frozen designs, optional simulation section, perturbation channels, run metadata,
overrides, and the figures."""

from __future__ import annotations

import hashlib
import importlib
import json
import math
import subprocess
import sys
import types

import numpy as np
import pytest
import yaml
from conftest import CONFIGS, ROOT, chain3
from scipy.integrate import solve_ivp

import homdisc_cli as hd
from homdisc_cli.core.homogeneity import (
    delta_of_hnorm,
    fixed_time_bound,
    hnorm_of_delta,
    settling_time,
    time_to_level,
)
from homdisc_cli.errors import SpecError

FT = CONFIGS / "paper_si_ft.yaml"
FXT = CONFIGS / "paper_si_fxt.yaml"
CASCADE = CONFIGS / "paper_cascade.yaml"


@pytest.fixture(scope="module")
def d_ft():
    return hd.design(FT)


@pytest.fixture(scope="module")
def d_fxt():
    return hd.design(FXT)


# --------------------------------------------------------------------------- API names


def test_top_level_functions_are_not_shadowed_by_submodules():
    """No subpackage shares a name with an API function, so importing every module of the
    package (as a user's import of a submodule would) leaves ``hd.design`` and the others
    the API's functions (no module-class trick needed)."""
    import pkgutil

    import homdisc_cli

    for info in pkgutil.walk_packages(homdisc_cli.__path__, "homdisc_cli."):
        if not info.name.endswith("__main__"):
            importlib.import_module(info.name)
    api = importlib.import_module("homdisc_cli.app.api")
    for name in ("simulate", "certify", "design", "load_spec"):
        assert getattr(homdisc_cli, name) is getattr(api, name), name
    from homdisc_cli import simulate

    assert callable(simulate) and simulate.__module__ == "homdisc_cli.app.api"
    assert type(homdisc_cli) is types.ModuleType  # a plain module
    from homdisc_cli.simulation.simulate import simulate as low_level

    assert low_level is not api.simulate


def test_python_dash_m_runs_the_cli():
    r = subprocess.run([sys.executable, "-m", "homdisc_cli", "--version"], cwd=ROOT,
                       capture_output=True, text=True, env={"PYTHONPATH": str(ROOT),
                                                            "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"homdisc {hd.__version__}"


class _StateSpace:  # duck-typed python-control StateSpace
    def __init__(self, A, B):
        self.A, self.B = np.asarray(A, float), np.asarray(B, float)
        self.C, self.D = np.eye(len(A)), np.zeros((len(A), self.B.shape[1]))


def test_state_space_object_where_a_pair_is_expected():
    from homdisc_cli.synthesis.design import remark_XY

    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    B = np.array([[0.0], [1.0]])
    X, Y = remark_XY(-1.0, 2.0)  # given X, Y: no SDP
    d1 = hd.design(_StateSpace(A, B), mu=-1.0, rho=2.0, X=X, Y=Y)
    d2 = hd.design(A, B, mu=-1.0, rho=2.0, X=X, Y=Y)
    np.testing.assert_allclose(d1.K, d2.K, rtol=1e-12)
    np.testing.assert_allclose(np.diag(d1.Gd), [2.0, 1.0], atol=1e-12)
    d3 = hd.design_controller(_StateSpace(A, B), mu=-1.0, rho=2.0, X=X, Y=Y)
    np.testing.assert_allclose(d3.K, d2.K, rtol=1e-12)
    A4 = np.zeros((4, 4))
    A4[0, 1] = A4[2, 3] = 1.0
    B4 = np.array([[0, 0], [1, 0], [0, 0], [0, 1]], float)
    md = importlib.import_module("homdisc_cli.synthesis.multi").design_blocks(
        _StateSpace(A4, B4), None, [2, 2], [-1.0, -1.0], [2.0, 2.0],
        overrides=[(X, Y), (X, Y)])
    np.testing.assert_allclose(md.designs[1].K, d2.K, rtol=1e-12)
    with pytest.raises(Exception, match="B"):
        hd.design(A, mu=-1.0, rho=2.0)


def test_simulate_returns_trajectories_mapping_and_plots():
    runs = hd.simulate(FT, "explicit,consistent")
    assert list(runs) == ["explicit", "consistent"]
    r = runs["consistent"]
    assert r.t.shape == (161,) and r.x.shape == (161, 3) and r.u.shape == (161, 1)
    assert r.metrics["settling_time"] == pytest.approx(4.65)  # the paper's Fig. 2
    assert runs["explicit"].metrics["settling_time"] is None  # chatters
    one = hd.simulate(FT, "consistent")
    np.testing.assert_array_equal(one.x, r.x)
    from matplotlib.figure import Figure

    assert isinstance(r.plot(), Figure)
    fig = runs.plot(overlay=True)
    assert isinstance(fig, Figure)
    states = fig.axes[0]
    assert len(states.get_lines()) == 2 * 3  # every scheme's three states on one axes
    assert "time t (s)" in fig.axes[2].get_xlabel()


# --------------------------------------------------------------------------- homogeneity


def test_time_to_level_matches_the_closed_form_flow(d_ft, d_fxt):
    from homdisc_cli.core.flow import Flow

    for d, x0 in ((d_ft, np.array([1.0, -1.0, 0.0])), (d_fxt, np.array([110.0, -110.0, 0]))):
        fl = Flow(d)
        r0 = float(d.dil.norm(x0))
        for r in (0.5 * r0, 0.1 * r0, 1e-3 * r0):
            t = time_to_level(r0, r, d.mu, d.rho)
            assert float(d.dil.norm(fl.advance(t, x0))) == pytest.approx(r, rel=1e-8)
    T = settling_time(float(d_ft.dil.norm(np.array([1.0, -1, 0]))), d_ft.mu, d_ft.rho)
    fl = Flow(d_ft)
    x0 = np.array([1.0, -1.0, 0.0])
    assert np.all(fl.advance(T * (1 + 1e-9), x0) == 0)
    assert d_ft.dil.norm(fl.advance(T * (1 - 1e-3), x0)) > 0
    # μ > 0: entering ‖x‖_d ≤ 1 takes less than 1/(ρμ) from anywhere, and tends to it
    b = fixed_time_bound(d_fxt.mu, d_fxt.rho)
    assert b == pytest.approx(1.0 / (d_fxt.mu * d_fxt.rho))
    ts = [time_to_level(r0, 1.0, d_fxt.mu, d_fxt.rho) for r0 in (10.0, 1e6, 1e300)]
    assert ts[0] < ts[1] < ts[2] <= b and ts[2] == pytest.approx(b, rel=1e-12)
    assert fixed_time_bound(-0.25, 1.0) == math.inf


@pytest.mark.parametrize("which", ["ft", "fxt"])
def test_delta_stands_for_the_state_norm_at_h(which, d_ft, d_fxt):
    """A state of norm r sampled with h moves like a unit state sampled with δĥ,
    δĥ = h·r^μ (homogeneity of the discretization)."""
    from homdisc_cli.schemes.sampling import Sampler

    d, h = (d_ft, 0.05) if which == "ft" else (d_fxt, 0.2)
    base = Sampler(d, h)
    hhat = base.hhat
    rng = np.random.default_rng(3)
    for r in (0.3, 2.0, 40.0):
        v = rng.normal(size=3)
        v = d.dil.apply(-math.log(d.dil.norm(v)), v)  # ‖v‖_d = 1
        assert d.dil.norm(v) == pytest.approx(1.0, rel=1e-12)
        x = d.dil.apply(math.log(r), v)
        assert d.dil.norm(x) == pytest.approx(r, rel=1e-10)
        delta = delta_of_hnorm(r, d.mu, hhat, h)
        assert hnorm_of_delta(delta, d.mu, hhat, h) == pytest.approx(r, rel=1e-12)
        zx = Sampler(d, h).z(x)
        zv = Sampler(d, delta * hhat).z(v)
        assert d.dil.norm(zx) / r == pytest.approx(d.dil.norm(zv), rel=1e-7)
        # and not for a wrong relation (δ = h/ĥ, the plain ratio of the periods)
        zw = Sampler(d, h).z(v)
        assert abs(d.dil.norm(zw) - d.dil.norm(zx) / r) > 1e-6


def test_certificate_reads_every_h_and_places_x0():
    c = hd.certify(FT, delta_points=40, sphere_points=100)
    cert = c.certificate
    assert cert["all_h"]["holds"] and "EVERY sampling period" in cert["all_h"]["statement"]
    at = cert["at_h"]
    # the grid end δ = r* stands for the radius at h (an independent formula)
    assert at["hnorm_min"] == pytest.approx(cert["radius_at_h"]["value"], rel=1e-10)
    d = hd.design(FT)
    r0 = float(d.dil.norm(np.array([1.0, -1.0, 0.0])))
    assert at["x0_hnorm"] == pytest.approx(r0)
    assert at["x0_delta"] == pytest.approx(0.05 * r0 ** -0.25 / cert["hhat"])
    assert at["x0_on_grid"]


# --------------------------------------------------------------------------- spec


def test_design_and_certify_without_simulation_section(write_spec):
    data = chain3()
    del data["simulation"]
    p = write_spec(data)
    spec = hd.load_spec(p)
    assert spec.simulation is None
    assert hd.design(spec).K.shape == (1, 3)
    c = hd.certify(spec, delta_points=10, sphere_points=20)
    assert "x0_hnorm" not in c.certificate["at_h"]
    with pytest.raises(SpecError, match=rf"{p}: simulation: required"):
        hd.simulate(spec)


def test_overrides_are_validated_like_the_file():
    s = hd.load_spec(FT, ["simulation.t_final=20", "simulation.x0=[2, 0, 0]", "h=1e-2"])
    assert s.simulation.t_final == 20.0 and s.simulation.x0 == [2.0, 0.0, 0.0]
    assert s.h == 0.01
    assert s.overrides == ["simulation.t_final=20", "simulation.x0=[2, 0, 0]", "h=1e-2"]
    s2 = hd.load_spec(FT, ["design.X[0][0]=1.0", "noise.perturbation.kind=none"])
    assert s2.noise.perturbation.kind == "none"
    with pytest.raises(SpecError, match=r"simulation\.t_final"):
        hd.load_spec(FT, ["simulation.t_final=-1"])
    with pytest.raises(SpecError, match=r"simulation\.tfinal.*unknown key"):
        hd.load_spec(FT, ["simulation.tfinal=3"])
    with pytest.raises(SpecError, match="KEY=VALUE"):
        hd.load_spec(FT, ["simulation.t_final"])
    with pytest.raises(SpecError, match=r"x0.*length n = 3"):
        hd.load_spec(FT, ["simulation.x0=[1, 2]"])


# --------------------------------------------------------------------------- channels


class _Shifted:
    """A scheme whose input is the wrapped scheme's plus a given sequence (to build the
    matched-perturbation reference by hand)."""

    def __init__(self, inner, q):
        self.inner, self.q, self.k = inner, q, 0
        self.name, self.exact_flow = inner.name, False

    def reset(self):
        self.inner.reset()
        self.k = 0

    def control(self, x):
        u = self.inner.control(x) + self.q[self.k]
        self.k += 1
        return u


def test_input_channel_perturbation_is_matched(d_ft):
    from homdisc_cli.schemes.sampling import make_scheme
    from homdisc_cli.simulation.noise import ROLE_PERTURBATION, Signal
    from homdisc_cli.simulation.simulate import simulate

    A, B, h = d_ft.A, d_ft.B, 0.05
    sig = Signal(kind="uniform", amplitude=0.3, seed=4, role=ROLE_PERTURBATION)
    x0 = np.array([1.0, -1.0, 0.0])
    res = simulate(A, B, h, make_scheme("explicit", d_ft, h), x0, 2.0, perturbation=sig,
                   channel=B)
    q = sig.sequence(40, 1, h)
    ref = simulate(A, B, h, _Shifted(make_scheme("explicit", d_ft, h), q), x0, 2.0)
    np.testing.assert_allclose(res.x, ref.x, rtol=1e-12, atol=1e-14)
    full = simulate(A, B, h, make_scheme("explicit", d_ft, h), x0, 2.0, perturbation=sig)
    assert np.max(np.abs(full.x - res.x)) > 1e-3


def test_matrix_channel_sinusoid_is_integrated_exactly(d_ft):
    from homdisc_cli.schemes.sampling import make_scheme
    from homdisc_cli.simulation.noise import Signal
    from homdisc_cli.simulation.simulate import simulate

    A, B, h = d_ft.A, d_ft.B, 0.05
    E = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, -2.0]])
    sig = Signal(kind="sinusoid", amplitude=0.2, frequency=7.0, phase=0.3)
    x0 = np.array([1.0, -1.0, 0.0])
    res = simulate(A, B, h, make_scheme("consistent", d_ft, h), x0, 0.5, perturbation=sig,
                   channel=E)
    e = E @ np.ones(2)
    for k in (0, 5):
        u = res.u[k]

        def f(t, x, u=u):
            return A @ x + B @ u + 0.2 * np.sin(7.0 * t + 0.3) * e

        sol = solve_ivp(f, (res.t[k], res.t[k + 1]), res.x[k], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(res.x[k + 1], sol.y[:, -1], rtol=1e-9, atol=1e-12)


def test_channel_in_the_spec(write_spec):
    noise = {"perturbation": {"kind": "uniform", "amplitude": 0.05, "seed": 1,
                              "channel": "input"}}
    p = write_spec(chain3(noise=noise, simulation={"x0": [1, -1, 0], "t_final": 1.0}))
    a = hd.simulate(p, "explicit")
    noise["perturbation"]["channel"] = [0, 0, 1]  # the same E = B as a matrix
    q = write_spec(chain3(noise=noise, simulation={"x0": [1, -1, 0], "t_final": 1.0}),
                   name="m.yaml")
    b = hd.simulate(q, "explicit")
    np.testing.assert_array_equal(a.x, b.x)
    assert hd.load_spec(p).perturbation_channel().shape == (3, 1)


# --------------------------------------------------------------------------- theory in simulate


def test_simulate_reports_the_theory_beside_the_measurement():
    runs = hd.simulate(FT, "continuous")
    th = runs.theory
    r0 = th["hnorm_x0"]
    assert th["settling_time"] == pytest.approx(r0 ** 0.25 / 0.25)
    # the sampled continuous loop obeys ‖x(t)‖_d^{-μ} = ‖x0‖_d^{-μ} + μρt
    live = runs.hnorm > 0
    pred = r0 ** 0.25 - 0.25 * runs.t[live]
    np.testing.assert_allclose(runs.hnorm[live] ** 0.25, pred, rtol=0, atol=1e-7)
    fx = hd.simulate(FXT, "continuous")
    t1 = fx.theory["time_to_unit_ball"]
    assert fx.theory["time_to_unit_ball_bound"] == pytest.approx(4.0)  # 1/(ρμ), ρ=1, μ=1/4
    assert t1 < 4.0
    assert t1 <= fx.metrics["time_to_unit_ball"] < t1 + 0.2 + 1e-12  # the next sample


def test_multi_input_theory_per_block():
    s = hd.simulate(CASCADE, "continuous")
    blocks = s.theory["blocks"]
    assert [b["mu"] for b in blocks] == [-0.25, -1.0]
    # block 2 is autonomous: its measured settling time is its theory's, to a sample
    meas = s.metrics["blocks"][1]["settling_time"]
    assert abs(meas - blocks[1]["settling_time"]) <= 0.05 + 1e-12


# ------------------------------------------------------------- frozen designs, metadata


def test_frozen_design_chain_and_metadata(tmp_path):
    from homdisc_cli.app.certify import run_certify
    from homdisc_cli.app.design import run_design
    from homdisc_cli.app.simulate import run_simulate

    spec = hd.load_spec(CONFIGS / "sdp_chain3_fxt.yaml")
    out = tmp_path / "d"
    gains, _ = run_design(spec, out)
    sha = hashlib.sha256((CONFIGS / "sdp_chain3_fxt.yaml").read_bytes()).hexdigest()
    g = json.loads((out / "gains.json").read_text())
    assert g["homdisc_version"] == hd.__version__ and g["spec_sha256"] == sha
    assert np.asarray(g["K"]).shape == (1, 3)
    frozen = yaml.safe_load((out / "frozen.yaml").read_text())
    assert np.allclose(frozen["design"]["X"], g["X"])
    fs = hd.load_spec(out)  # the directory stands for its frozen.yaml
    assert fs.source == str(out / "frozen.yaml")
    np.testing.assert_allclose(hd.design(fs).K, g["K"], rtol=1e-9)
    cert, _ = run_certify(fs, tmp_path / "c", delta_points=10, sphere_points=20,
                          progress=False)
    c = json.loads((tmp_path / "c" / "certificate.json").read_text())
    assert c["spec_path"] == str(out / "frozen.yaml") and np.allclose(c["K"], g["K"])
    assert c["spec_sha256"] == hashlib.sha256((out / "frozen.yaml").read_bytes()).hexdigest()
    summ, _ = run_simulate(fs, tmp_path / "s", schemes=["consistent"])
    s = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert s["homdisc_version"] == hd.__version__ and np.allclose(s["K"], g["K"])


def test_gains_are_checked_against_the_spec(tmp_path, write_spec):
    from homdisc_cli.app.design import run_design
    from homdisc_cli.spec.frozen import apply_gains

    base = chain3(mu=-0.5)
    p = write_spec(base)
    run_design(hd.load_spec(p), tmp_path / "d")
    gains = tmp_path / "d" / "gains.json"
    ok = apply_gains(hd.load_spec(p), gains)
    np.testing.assert_allclose(hd.design(ok).K, json.loads(gains.read_text())["K"],
                               rtol=1e-9)
    other_mu = write_spec(chain3(mu=-0.25), name="mu.yaml")
    with pytest.raises(SpecError, match=rf"{gains}: mu: the gains were designed for"):
        apply_gains(hd.load_spec(other_mu), gains)
    other_A = write_spec(chain3(mu=-0.5, A=[[0, 2, 0], [0, 0, 1], [0, 0, 0]]), name="A.yaml")
    with pytest.raises(SpecError, match=rf"{gains}: A:"):
        apply_gains(hd.load_spec(other_A), gains)
    # a gains file that does not record A: the linear matrix inequality catches it
    g = json.loads(gains.read_text())
    del g["A"], g["B"]
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(g))
    with pytest.raises(SpecError, match=rf"{bare}: .*(LMI|inequality|residual)"):
        apply_gains(hd.load_spec(other_A), bare)


# --------------------------------------------------------------------------- plots


def test_lambda_min_figure_counts_failures_symlog_and_h_axis():
    from homdisc_cli.output.certify_plots import lambda_min_figure

    c = hd.certify(FXT, delta_points=60, sphere_points=30)
    cert = c.certs[0]
    nbad = int(np.sum(~(cert.lambda_min > 0)))
    assert 0 < nbad < cert.lambda_min.size  # the fixed-time example fails k* = 1 at large δ
    fig = lambda_min_figure(cert, "t", h=0.2, x0_delta=c.certificate["at_h"]["x0_delta"])
    title = fig._suptitle.get_text()
    assert f"fails at {nbad} of {cert.lambda_min.size} grid points" in title
    ax = fig.axes[0]
    assert ax.get_yscale() == "symlog"
    sec = [a for a in ax.child_axes]
    assert sec and "h = 0.2" in sec[0].get_xlabel()
    fwd = sec[0]._functions[0]
    np.testing.assert_allclose(fwd(np.array([0.5])), hnorm_of_delta(0.5, cert.mu, cert.hhat,
                                                                     0.2))
    assert any("x0" in t.get_text() for t in ax.texts)


def _top_ticks_on_screen(fig):
    """(value, pixel x) of the visible tick labels of the top (‖x‖_d) axis."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    canvas.draw()
    r = canvas.get_renderer()
    sec = fig.axes[0].child_axes[0]
    out = []
    for t in sec.xaxis.get_major_ticks():
        if t.label2.get_visible() and t.label2.get_text():
            bb = t.label2.get_window_extent(r)
            out.append((float(t.get_loc()), 0.5 * (bb.x0 + bb.x1)))
    return sorted(out, key=lambda p: p[1])


@pytest.mark.parametrize("cfg, decreasing", [("paper_si_ft", True), ("paper_si_fxt", False)])
def test_hnorm_top_axis_runs_the_right_way(cfg, decreasing):
    """δĥ = h·‖x‖_d^μ: for μ < 0 a larger δ stands for a smaller ‖x‖_d, so the top axis of
    both certificate figures decreases left to right (and increases for μ > 0); a label's
    value matches the δ below it through the same relation."""
    from homdisc_cli.output.certify_plots import lambda_min_figure, theta_figure

    spec = hd.load_spec(CONFIGS / f"{cfg}.yaml")
    c = hd.certify(spec, delta_points=30, sphere_points=20)
    cert = c.certs[0]
    for make in (lambda_min_figure, theta_figure):
        fig = make(cert, "t", h=float(spec.h))
        ticks = _top_ticks_on_screen(fig)
        assert len(ticks) >= 3
        vals = [v for v, _ in ticks]
        assert vals == sorted(vals, reverse=decreasing)
        ax = fig.axes[0]
        (v, px) = ticks[len(ticks) // 2]
        delta_below = ax.transData.inverted().transform((px, 0))[0]
        assert hnorm_of_delta(delta_below, cert.mu, cert.hhat, float(spec.h)) == pytest.approx(
            v, rel=0.05)


@pytest.mark.parametrize("name", ["load_spec", "design", "certify", "simulate"])
def test_api_functions_document_every_parameter(name):
    """numpydoc: a Parameters section naming every parameter, and a Returns section."""
    import inspect

    fn = getattr(hd, name)
    doc = inspect.getdoc(fn) or ""
    assert "Parameters\n----------" in doc and "Returns\n-------" in doc
    section = doc.split("Parameters\n----------")[1].split("Returns\n-------")[0]
    documented: set[str] = set()
    for line in section.splitlines():
        if " : " in line and not line.startswith(" "):
            documented |= {w.strip() for w in line.split(" : ")[0].split(",")}
    missing = set(inspect.signature(fn).parameters) - documented
    assert not missing, (name, missing)
