"""homdisc tune: the search returns designs that satisfy the LMI (12), whose certificate
recomputed independently holds, that are never worse than the start; seeded runs repeat;
bad tune options are exit 2 with one line."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from conftest import chain3

from homdisc_cli.certificate import certify_design
from homdisc_cli.errors import HomdiscError
from homdisc_cli.synthesis.design import design_controller, lmi_residual
from homdisc_cli.tune.search import score_of, tune_design

GRID = dict(delta_points=60, sphere_points=300)


def chain(n):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    return A, B


@pytest.fixture(scope="module")
def tuned2():
    """Double integrator, μ = −0.2, ρ = 1, k_max = 1: the default SDP design fails the
    k* = 1 test (λ_min(Δ) < 0 somewhere on the grid)."""
    A, B = chain(2)
    return tune_design(A, B, -0.2, 1.0, budget=120, k_max=1, **GRID)


def test_tuned_design_satisfies_lmi_and_certificate_recomputed(tuned2):
    r = tuned2
    assert r.start["kstar"] is None  # the start does not certify with k_max = 1
    assert r.certified
    d = r.design
    assert lmi_residual(d.A0, d.B, d.Gd, d.rho, d.X, d.Y) <= 1e-10
    # independent recomputation: a new design from the returned X, Y and a new certificate
    A, B = chain(2)
    d2 = design_controller(A, B, r.mu, r.rho, X=d.X, Y=d.Y, polish=False)
    c2 = certify_design(d2, k_max=1, **GRID)
    assert c2.holds and c2.kstar == 1
    assert c2.k1_holds and np.all(c2.lambda_min > 0)
    assert c2.margin == pytest.approx(r.certificate.margin, rel=1e-9)


def test_tuning_never_worse_than_start():
    A, B = chain(3)
    # k_max = 2 at μ = −0.1: the default design needs k* = 3; the budget is tiny, so the
    # search may well not succeed, but what it returns must not be worse than the start
    r = tune_design(A, B, -0.1, 1.0, budget=8, k_max=2, maxfev=6, **GRID)
    c = r.certificate
    s, _ = score_of(c.per_k_worst, [c.k_ok(k) for k in range(1, c.k_max + 1)])
    assert s <= r.start["score"] + 1e-12


@pytest.mark.slow
def test_deterministic_for_a_seed():
    A, B = chain(2)
    kw = dict(budget=300, k_max=1, seed=3, **GRID)
    r1 = tune_design(A, B, -0.2, 1.0, **kw)
    r2 = tune_design(A, B, -0.2, 1.0, **kw)
    assert not r1.stopped_by_budget and not r2.stopped_by_budget
    np.testing.assert_array_equal(r1.gamma, r2.gamma)
    assert [t["score"] for t in r1.trace] == [t["score"] for t in r2.trace]
    np.testing.assert_array_equal(r1.design.X, r2.design.X)


def test_evaluation_budget_makes_the_search_independent_of_the_clock(monkeypatch):
    """With max_evaluations the search stops after that many evaluations, and a clock
    running 20 times faster (a slower machine, or a loaded one) changes nothing."""
    import homdisc_cli.tune.search as search

    A, B = chain(3)
    kw = dict(budget=600, k_max=2, maxfev=6, max_evaluations=4, **GRID)
    r1 = tune_design(A, B, -0.1, 1.0, **kw)
    assert r1.stopped_by == "evaluations" and not r1.stopped_by_budget
    assert r1.evaluations == 4 == len(r1.trace)
    real = search.time.perf_counter
    t0 = real()
    monkeypatch.setattr(search.time, "perf_counter", lambda: t0 + 20.0 * (real() - t0))
    r2 = tune_design(A, B, -0.1, 1.0, **kw)
    monkeypatch.undo()
    assert r2.stopped_by == "evaluations"
    assert [t["score"] for t in r1.trace] == [t["score"] for t in r2.trace]
    np.testing.assert_array_equal(r1.design.X, r2.design.X)
    assert r1.summary()["stopped_by"] == "evaluations"
    with pytest.raises(HomdiscError, match="max_evaluations"):
        tune_design(A, B, -0.1, 1.0, max_evaluations=0)


def test_score_orders_certified_before_uncertified():
    k_max = 5
    ok = [False, False, True, True, True]
    s_cert, k = score_of(np.array([3.0, 1.2, 0.999, 0.99, 0.98]), ok)
    assert k == 3 and s_cert < k_max
    s_none, k2 = score_of(np.array([3.0, 1.2, 1.001, 1.01, 1.02]), [False] * 5)
    assert k2 is None and s_none > k_max
    s_k4, _ = score_of(np.array([3.0, 1.2, 1.1, 0.5, 0.4]), [False, False, False, True, True])
    assert s_cert < s_k4  # smaller k* first, whatever the margin


@pytest.mark.slow
def test_cli_tune_writes_outputs_and_certify_accepts(cli, write_spec, tmp_path):
    spec = chain3(A=[[0, 1], [0, 0]], B=[[0], [1]], mu=-0.2, rho=1.0,
                  simulation={"x0": [1, 0], "t_final": 1.0},
                  certify={"k_max": 1, "delta_points": 40, "sphere_points": 200},
                  tune={"mu": [-0.2, -0.05], "budget": 120, "seed": 1})
    p = write_spec(spec)
    out = tmp_path / "out"
    r = cli("tune", p, "-o", out, "--no-progress")
    assert r.exit_code == 0, r.stdout + r.stderr
    for f in ("tuned.yaml", "certificate.json", "tune_trace.csv", "tune_search.png"):
        assert (out / f).exists(), f
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["holds"] and cert["tune"]["certified"]
    tuned = yaml.safe_load((out / "tuned.yaml").read_text())
    assert "X" in tuned["design"] and "Y" in tuned["design"]
    header = (out / "tune_trace.csv").read_text().splitlines()[0]
    assert header.startswith("block,evaluation,phase,mu,rho,kstar,score")
    r2 = cli("certify", out / "tuned.yaml", "-o", tmp_path / "cert", "--no-progress")
    assert r2.exit_code == 0, r2.stdout + r2.stderr
    c2 = json.loads((tmp_path / "cert" / "certificate.json").read_text())
    assert c2["kstar"]["found"] == cert["kstar"]["found"]


@pytest.mark.parametrize(
    "tune, args, text",
    [
        ({"mu": [-0.02, -0.2]}, [], "tune.mu"),
        ({"mu": [-0.3, 0.1]}, [], "tune.mu"),
        ({"mu": [-0.2, -0.1]}, [], "tune.mu"),  # the spec's mu (-0.25) outside
        ({"mu": [-0.3]}, [], "tune.mu"),
        ({"rho": [-1.0, 2.0]}, [], "tune.rho"),
        ({"rho": [2.0, 3.0]}, [], "tune.rho"),
        ({"budget": -5}, [], "tune.budget"),
        ({"max_evaluations": 0}, [], "tune.max_evaluations"),
        ({"speed": 3}, [], "tune"),
        ({}, ["--budget", "-1"], "--budget"),
    ],
)
def test_bad_tune_options_exit_2_one_line(cli, write_spec, tmp_path, tune, args, text):
    p = write_spec(chain3(tune=tune))
    out = tmp_path / "out"
    r = cli("tune", p, "-o", out, "--no-progress", *args)
    assert r.exit_code == 2, r.stdout + r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], r.stderr
    assert "Traceback" not in r.stdout + r.stderr
    assert not out.exists()


@pytest.mark.slow
def test_multi_input_tunes_each_block(cli, write_spec, tmp_path):
    from conftest import multi

    p = write_spec(multi(certify={"delta_points": 30, "sphere_points": 100, "k_max": 4},
                         tune={"budget": 60}))
    out = tmp_path / "out"
    r = cli("tune", p, "-o", out, "--no-progress")
    assert r.exit_code in (0, 1), r.stdout + r.stderr
    tuned = yaml.safe_load((out / "tuned.yaml").read_text())
    ov = tuned["design"]["blocks_override"]
    assert [len(b["X"]) for b in ov] == [3, 2]
    cert = json.loads((out / "certificate.json").read_text())
    assert len(cert["tune"]["blocks"]) == 2
    assert cert["holds"] == (r.exit_code == 0)


@pytest.mark.slow
def test_eight_chain_at_mu_minus_0_2_is_tuned_to_a_certificate():
    """The 8-integrator chain at μ = −0.2, ρ = 1 (h-free certificate, default grid 200 δ ×
    2000 sphere points, k_max = 10): the default design has no k* ≤ 10; tune finds a
    member of the family with one (k* = 9 measured, about 60 s), counted in evaluations so
    that the result does not depend on the machine."""
    A, B = chain(8)
    r = tune_design(A, B, -0.2, 1.0, budget=1800, max_evaluations=60)
    assert r.start["kstar"] is None
    assert r.certified and r.stopped_by is None, (r.stopped_by, r.evaluations)
    assert r.certificate.holds and r.kstar is not None and r.kstar <= 10
    # recomputed independently of the search: the full-grid certificate holds
    c = certify_design(r.design)
    assert c.holds and c.kstar == r.kstar
