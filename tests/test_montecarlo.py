"""Monte Carlo studies (homdisc_cli.simulation.montecarlo, simulate --runs).

The vectorized runs are checked against the single-trajectory simulator, which is an
independent code path (per-state control evaluation, its own noise draw), and against the
definitions of the initial-state sets.

Tolerance of the run-0-vs-single comparisons: both paths evaluate the same maps, whose
batch and single-state evaluations differ by a few ulps times the control's condition
number (≤ ~1e2 for these chains, issue on accuracy), i.e. ≲ 1e-13 per step. For the
consistent and full schemes the closed loop contracts (finite-time stable), so the
difference stays of that order over the K ≤ 200 samples; 1e-9 relative leaves a margin of
10³ over K·κ·ε ≈ 4e-12. The explicit loop chatters (not contracting), so only its first
samples are compared. Once a finite-time loop has reached 0 its state is the rounding
residue of the cancellations at the scale of the trajectory (the exact value is 0), so the
comparison is also absolute at ATOL·max‖x‖ (ε times a condition number ≲ 1e3).
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import CONFIGS, chain3, multi

from homdisc_cli.errors import SpecError
from homdisc_cli.schemes.multi import make_multi_scheme
from homdisc_cli.schemes.sampling import make_scheme
from homdisc_cli.simulation.montecarlo import NOISE_CHUNK, _Noise, draw_x0, simulate_runs
from homdisc_cli.simulation.noise import ROLE_MEASUREMENT, Signal
from homdisc_cli.simulation.simulate import simulate
from homdisc_cli.spec.config import load_spec, parse_spec
from homdisc_cli.synthesis.design import design_controller
from homdisc_cli.synthesis.multi import design_blocks

PERT = Signal(kind="uniform", amplitude=0.01, seed=1)
MEAS = Signal(kind="gaussian", std=0.001, seed=2, role=ROLE_MEASUREMENT)
REL = 1e-9  # see the module docstring
ATOL = 1e-12


def _close(a, b):
    np.testing.assert_allclose(a, b, rtol=REL, atol=ATOL * np.max(b))


@pytest.fixture(scope="module")
def ft():
    s = load_spec(CONFIGS / "paper_si_ft.yaml")
    return s, design_controller(**s.design_kwargs())


def _norms(x):
    return np.linalg.norm(x, axis=1)


@pytest.mark.parametrize("name", ["consistent", "full", "explicit", "semi_implicit",
                                  "continuous"])
def test_run0_is_the_single_trajectory(ft, name):
    s, d = ft
    sc = make_scheme(name, d, s.h)
    X0 = draw_x0(s.x0_array(), 5, {"kind": "ball", "radius": 2.0, "seed": 4}, d.dil)
    T = 3.0 if name == "continuous" else 8.0
    R = simulate_runs(d.A, d.B, s.h, sc, X0, T, PERT, MEAS, P=d.P)
    for i in (0, 3):  # run i = the single simulation with realisation i
        r = simulate(d.A, d.B, s.h, sc, X0[i], T, perturbation=PERT.for_run(i),
                     measurement=MEAS.for_run(i))
        nr = _norms(r.x)
        upto = len(nr) if name in ("consistent", "full", "continuous") else 10
        _close(R.norms[:upto, i], nr[:upto])


def test_runs_differ_in_noise_and_run0_is_the_spec_stream(ft):
    s, d = ft
    sc = make_scheme("consistent", d, s.h)
    X0 = np.repeat(s.x0_array()[None], 3, axis=0)
    R = simulate_runs(d.A, d.B, s.h, sc, X0, 8.0, PERT, None)
    assert not np.allclose(R.norms[-1, 0], R.norms[-1, 1])
    r = simulate(d.A, d.B, s.h, sc, X0[0], 8.0, perturbation=PERT)
    _close(R.norms[:, 0], _norms(r.x))


@pytest.mark.parametrize("sig", [PERT, MEAS, Signal(kind="sinusoid", amplitude=0.1,
                                                    frequency=3.0)])
def test_chunked_noise_equals_each_runs_sequence(sig):
    K = 2 * NOISE_CHUNK + 17  # crosses chunk boundaries
    nz = _Noise(sig, 4, 3, K, 0.05)
    got = np.stack([nz.at(k) for k in range(K)], axis=1)  # (N, K, p)
    for i in range(4):
        np.testing.assert_array_equal(got[i], sig.for_run(i).sequence(K, 3, 0.05))


def test_ball_and_box_draws(ft):
    s, d = ft
    X = draw_x0(s.x0_array(), 400, {"kind": "ball", "radius": 2.5, "seed": 1}, d.dil)
    np.testing.assert_array_equal(X[0], s.x0_array())
    r = d.dil.norm(X[1:])
    assert np.all(r <= 2.5 * (1 + 1e-12)) and np.all(r > 0)
    # radius uniform in (0, R]: about half of the draws below R/2
    assert 0.4 < np.mean(r < 1.25) < 0.6
    lo, hi = [-1, 0, 2], [1, 0.5, 3]
    X = draw_x0(s.x0_array(), 300, {"kind": "box", "lo": lo, "hi": hi, "seed": 1})
    assert np.all(X[1:] >= lo) and np.all(X[1:] <= hi)
    with pytest.raises(SpecError, match="x0_set"):
        draw_x0(s.x0_array(), 3, {"kind": "ball", "radius": 1.0})


def test_metrics_per_run_match_the_single_runs(ft):
    s, d = ft
    sc = make_scheme("consistent", d, s.h)
    X0 = draw_x0(s.x0_array(), 6, {"kind": "box", "lo": [-3, -3, -3], "hi": [3, 3, 3],
                                   "seed": 2})
    R = simulate_runs(d.A, d.B, s.h, sc, X0, 8.0, P=d.P)
    for i in range(6):
        m = simulate(d.A, d.B, s.h, sc, X0[i], 8.0).metrics
        assert R.metrics["settling_time"][i] == pytest.approx(m["settling_time"])
        hn = d.dil.norm(simulate(d.A, d.B, s.h, sc, X0[i], 8.0).x)
        first = np.flatnonzero(hn <= 1.0)
        assert R.metrics["time_to_unit_ball"][i] == pytest.approx(first[0] * s.h)


def test_divergence_is_per_run():
    s = load_spec(CONFIGS / "paper_si_fxt.yaml")
    d = design_controller(**s.design_kwargs())
    sc = make_scheme("explicit", d, s.h)
    X0 = np.array([[0.1, 0, 0], [110, -110, 0], [1e150, 0, 0]])
    R = simulate_runs(d.A, d.B, s.h, sc, X0, 10.0, divergence_bound=1e12)
    for i in range(3):
        r = simulate(d.A, d.B, s.h, sc, X0[i], 10.0, divergence_bound=1e12)
        assert bool(R.metrics["diverged"][i]) == r.diverged
    assert R.metrics["diverged"][1] and not R.metrics["diverged"][0]
    b = R.bands()
    assert b.shape == (len(R.t), 5) and np.isinf(b[-1, -1])


def test_multi_input_full_scheme_run0():
    md = design_blocks(**parse_spec(multi(), "m.yaml").multi_design_kwargs())
    sc = make_multi_scheme("full", md, 0.05)
    X0 = np.array([[1, -1, 0, 1, 0], [0.5, 0.2, -0.3, -1, 0.4]], dtype=float)
    R = simulate_runs(md.A, md.B, 0.05, sc, X0, 8.0)
    for i in range(2):
        r = simulate(md.A, md.B, 0.05, sc, X0[i], 8.0)
        _close(R.norms[:, i], _norms(r.x))


def test_cli_runs(tmp_path, cli):
    spec = tmp_path / "mc.yaml"
    d = chain3()
    d["simulation"]["x0_set"] = {"kind": "ball", "radius": 2.0, "seed": 3}
    spec.write_text(yaml.safe_dump(d))
    out = tmp_path / "o"
    r = cli("simulate", str(spec), "-o", str(out), "--runs", "20", "-s",
                "consistent,explicit", "--no-progress")
    assert r.exit_code == 0, r.output
    import json

    summ = json.loads((out / "summary.json").read_text())
    assert summ["runs"]["runs"] == 20
    c = summ["runs"]["schemes"]["consistent"]
    assert c["settled"] == 20 and c["diverged"] == 0
    assert c["settling_time"]["p5"] <= c["settling_time"]["p50"] <= c["settling_time"]["p95"]
    rows = (out / "runs_consistent.csv").read_text().splitlines()
    assert rows[0].startswith("run,x0_1,x0_2,x0_3,settling_time") and len(rows) == 21
    assert (out / "runs.png").stat().st_size > 0


def test_cli_runs_without_randomness_is_refused(tmp_path, cli):
    spec = tmp_path / "mc.yaml"
    spec.write_text(yaml.safe_dump(chain3()))
    r = cli("simulate", str(spec), "-o", str(tmp_path / "o"), "--runs", "5")
    assert r.exit_code == 2 and "x0_set" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("x0_set, field", [
    ({"kind": "box", "lo": [0, 0], "hi": [1, 1]}, "simulation.x0_set.lo"),
    ({"kind": "box", "lo": [1, 0, 0], "hi": [0, 1, 1]}, "x0_set"),
    ({"kind": "ball"}, "x0_set"),
    ({"kind": "cube", "radius": 1}, "x0_set.kind"),
])
def test_x0_set_validation(x0_set, field):
    d = chain3()
    d["simulation"]["x0_set"] = x0_set
    with pytest.raises(SpecError, match=field.replace(".", r"\.")):
        parse_spec(d, "s.yaml")
