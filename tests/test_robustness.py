"""The crashes, hangs and messages of issue 14, one test each (the data-loss cases are in
test_output_integrity.py / test_batch_integrity.py, the reader's limits in
test_yamlfile.py, the budgets in test_budget.py)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import X_FT, Y_FT
from typer.testing import CliRunner

from homdisc_cli import batch as B
from homdisc_cli.app.certify import compute_certify
from homdisc_cli.app.simulate import compute_simulate, run_simulate
from homdisc_cli.cli import EXIT_INTERNAL, app
from homdisc_cli.core.linalg import controllability_index
from homdisc_cli.errors import DesignError, HomdiscError
from homdisc_cli.spec.config import parse_spec
from homdisc_cli.synthesis.design import design_controller

ROOT = Path(__file__).resolve().parents[1]
CHAIN = [[0, 1, 0], [0, 0, 1], [0, 0, 0]]


def _spec(**over):
    d = {"A": CHAIN, "B": [[0], [0], [1]], "mu": -0.25, "rho": 1.0, "h": 0.05,
         "design": {"X": X_FT, "Y": Y_FT},
         "simulation": {"x0": [1, -1, 0], "t_final": 0.5, "schemes": ["explicit",
                                                                      "consistent"]},
         "certify": {"delta_points": 8, "sphere_points": 20, "k_max": 2}}
    for k, v in over.items():
        a, _, b = k.partition(".")
        if b:
            d[a][b] = v
        elif v is None:
            d.pop(a)
        else:
            d[a] = v
    return parse_spec(json.loads(json.dumps(d)), "s.yaml")


# -- crashes --------------------------------------------------------------------------


def _refused_fraction(mu):
    s = _spec(mu=mu, design=None)
    with pytest.raises(HomdiscError, match=r"delta_min_fraction >= ([0-9.e-]+)") as e:
        compute_certify(s, progress=False)
    frac = float(str(e.value).split("delta_min_fraction >= ")[1].split()[0])
    assert 1e-3 < frac < 1
    return frac


def test_certify_small_mu_is_refused_with_what_works():
    _refused_fraction(-0.008)


@pytest.mark.slow
@pytest.mark.parametrize("mu", [-0.005, -0.008])
def test_certify_small_mu_with_the_suggested_fraction_computes(mu):
    frac = _refused_fraction(mu)
    s2 = _spec(mu=mu, design=None, **{"certify.delta_min_fraction": min(frac * 1.05, 0.9)})
    run = compute_certify(s2, progress=False)
    assert np.all(np.isfinite(run.certs[0].lambda_min))


def test_certify_denormal_delta_min_fraction_refused():
    s = _spec(**{"certify.delta_min_fraction": 1e-300})
    with pytest.raises(HomdiscError, match="floating-point range"):
        compute_certify(s, progress=False)


def test_denormal_mu_is_refused_at_load():
    """μ = −5e-324: ĥ = 1/(|μ|ρn) is not a float; refused with the field named."""
    with pytest.raises(HomdiscError, match=r"s.yaml: mu: \|mu\| = 4.94e-324 is below"):
        _spec(mu=-5e-324, design=None)


def test_small_mu_simulates():
    run = compute_simulate(_spec(mu=-1e-12, design=None))
    for r in run.results.values():
        assert np.all(np.isfinite(r.x))


def test_one_dimensional_blocks_huge_coupling(tmp_path):
    s = _spec(A=[[0, 1e300], [0, 0]], B=[[1, 0], [0, 1]], blocks=[1, 1], mu=[1e-12, 1e-12],
              rho=[1.0, 1.0], design=None, **{"simulation.x0": [1, 1]})
    summary, code = run_simulate(s, tmp_path / "o")
    assert code == 0
    assert (tmp_path / "o" / "comparison.png").stat().st_size > 0


@pytest.mark.parametrize("x0,mu", [([1.7e308, 0, 0], -0.25),
                                   pytest.param([1e300, -1e300, 0], 0.25,
                                                marks=pytest.mark.slow)])
def test_plots_of_huge_states(tmp_path, x0, mu):
    over = {"simulation.x0": x0}
    s = _spec(**over) if mu < 0 else _spec(mu=mu, h=0.2, design=None, **over)
    summary, code = run_simulate(s, tmp_path / "o")
    assert code == 0
    png = (tmp_path / "o" / "comparison.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_two_block_continuous_finishes():
    s = _spec(A=[[0, 1], [0, 0]], B=[[1, 0], [0, 1]], blocks=[1, 1], mu=[-1, -1], rho=[1, 1],
              design=None, **{"simulation.x0": [1, 1], "simulation.t_final": 4.0})
    run = compute_simulate(s, schemes=["continuous"])
    r = run.results["continuous"]
    assert np.all(np.isfinite(r.x)) and r.metrics["settling_time"] is not None


def test_deep_nesting_in_batch_is_one_error_case(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    (d / "deep.yaml").write_text("A: " + "[" * 500 + "]" * 500 + "\n")
    (d / "ok.yaml").write_text((ROOT / "configs" / "paper_si_ft.yaml").read_text())
    res = B.run_batch([str(d)], tmp_path / "out", stages="design", jobs=1, progress=False)
    by = {r["name"]: r for r in res["cases"]}
    assert by["deep"]["status"] == "error" and "nested deeper" in by["deep"]["error"]
    assert by["paper-si-ft"]["status"] == "ok"


def test_alias_bomb_in_batch_writes_no_expanded_copy(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]" for i in range(1, 7)]
    (d / "b.yaml").write_text("\n".join(lines) + "\nname: *a6\n")
    res = B.run_batch([str(d)], tmp_path / "out", stages="design", jobs=1, progress=False)
    assert res["cases"][0]["status"] == "error"
    assert "expands to more than" in res["cases"][0]["error"]
    assert sum(p.stat().st_size for p in (tmp_path / "out").rglob("*")) < 100_000


# -- the CLI guard --------------------------------------------------------------------


def test_internal_error_is_one_line_exit_3(tmp_path, monkeypatch):
    import homdisc_cli.app.design as ad

    def boom(*a, **k):
        raise RuntimeError("boom")

    monkeypatch.setattr(ad, "compute_design", boom)
    spec = ROOT / "configs" / "paper_si_ft.yaml"
    r = CliRunner().invoke(app, ["design", str(spec), "-o", str(tmp_path / "o")])
    assert r.exit_code == EXIT_INTERNAL
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert lines == ["error: internal error: RuntimeError: boom; please report it (with the "
                     "spec and the command line; homdisc --debug shows the traceback)"]
    assert not (tmp_path / "o").exists()
    r = CliRunner().invoke(app, ["--debug", "design", str(spec), "-o", str(tmp_path / "o")])
    assert r.exit_code == EXIT_INTERNAL and "Traceback" in r.output


def test_warnings_are_collected_not_printed(tmp_path, monkeypatch):
    import homdisc_cli.app.design as ad

    real = ad.compute_design

    def noisy(*a, **k):
        warnings.warn("overflow encountered somewhere", RuntimeWarning, stacklevel=1)
        return real(*a, **k)

    monkeypatch.setattr(ad, "compute_design", noisy)
    spec = ROOT / "configs" / "paper_si_ft.yaml"
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        r = CliRunner().invoke(app, ["design", str(spec), "-o", str(tmp_path / "o")])
        assert r.exit_code == 0, r.output
        assert "Warning" not in r.output
        r = CliRunner().invoke(app, ["--debug", "design", str(spec), "-o", str(tmp_path / "p")])
        assert r.exit_code == 0 and "RuntimeWarning: overflow encountered" in r.output


@pytest.mark.slow
def test_stdout_to_dev_full_keeps_the_exit_code(tmp_path):
    spec = ROOT / "configs" / "paper_si_ft.yaml"
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "homdisc_cli.cli", "design", str(spec), "-o",
                            str(tmp_path / "o")], stdout=full, stderr=subprocess.PIPE,
                           text=True, check=False, env={"PYTHONPATH": str(ROOT),
                                                        "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr
    assert "standard output" in r.stderr and "Traceback" not in r.stderr
    assert (tmp_path / "o" / "gains.json").is_file()


# -- numerical honesty ----------------------------------------------------------------


def test_given_XY_scaled_by_1e300_is_the_same_design():
    A, Bm = np.array(CHAIN, float), np.array([[0.0], [0.0], [1.0]])
    d1 = design_controller(A, Bm, -0.25, 1.0, X=X_FT, Y=Y_FT)
    d2 = design_controller(A, Bm, -0.25, 1.0, X=np.array(X_FT) * 1e300,
                           Y=np.array(Y_FT) * 1e300)
    assert math.isfinite(d2.lmi_residual_given)
    assert d2.lmi_residual_given == pytest.approx(d1.lmi_residual_given, rel=1e-9)
    assert np.allclose(d2.K, d1.K, rtol=1e-9)


def test_badly_scaled_chain_is_a_numerical_failure_not_a_plant_property():
    A = 1e-8 * np.array(CHAIN, float)
    with pytest.raises(DesignError, match="numerical failure") as e:
        design_controller(A, np.array([[0.0], [0.0], [1.0]]), -0.25, 1.0)
    assert "rescal" in str(e.value)


def test_huge_entries_are_still_controllable():
    A = 1e200 * np.array(CHAIN, float)
    assert controllability_index(A, np.array([[0.0], [0.0], [1.0]])) == (3, 3)
    assert controllability_index(1e-200 * np.array(CHAIN, float),
                                 np.array([[0.0], [0.0], [1.0]])) == (3, 3)


def test_controllability_index_agrees_with_the_rank_definition():
    rng = np.random.default_rng(3)
    for _ in range(20):
        n, m = int(rng.integers(2, 7)), int(rng.integers(1, 3))
        A = rng.normal(size=(n, n)) * (rng.random((n, n)) < 0.4)
        Bm = rng.normal(size=(n, m)) * (rng.random((n, m)) < 0.7)
        k_ref, blk, cols = None, Bm, []
        for k in range(1, n + 1):
            cols.append(blk)
            if np.linalg.matrix_rank(np.hstack(cols)) == n:
                k_ref = k
                break
            blk = A @ blk
        assert controllability_index(A, Bm)[0] == k_ref


@pytest.mark.parametrize("text", [
    # the two inputs the long fuzz profile found: h at the smallest subnormal, and an entry
    # of A at the smallest subnormal (W_1 singular in double precision)
    '{"A": [[0, 1], [0, 0]], "B": [[0], [1]], "mu": -0.5, "rho": 1.0, "h": 5e-324, '
    '"simulation": {"x0": [1, 0], "t_final": 5e-324, "schemes": ["explicit", "consistent"]}}',
    '{"A": [[0, 5e-324], [0, 0]], "B": [[0], [1]], "mu": -0.5, "rho": 1.0, "h": 0.1, '
    '"simulation": {"x0": [0, 0], "t_final": 0.5, "schemes": ["explicit", "consistent"]}}',
])
def test_subnormal_h_or_entry_is_a_reasoned_refusal(text):
    import json

    from homdisc_cli.app.simulate import compute_simulate
    from homdisc_cli.errors import HomdiscError
    from homdisc_cli.spec.config import parse_spec

    spec = parse_spec(json.loads(text), "fuzz.yaml")
    with pytest.raises(HomdiscError, match="double precision"):
        compute_simulate(spec, t_final=spec.simulation.t_final)
