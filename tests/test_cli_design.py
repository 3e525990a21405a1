"""`homdisc design` / `homdisc schema` end to end: outputs (SPEC §14), and bad
input → exit 2, one line `error: ...` on stderr, no traceback, nothing written."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import BAD_SPECS, CONFIGS, ROOT, chain3

from homdisc_cli import __version__
from homdisc_cli.spec.config import load_spec

GAINS_KEYS = {
    "mu", "rho", "G0", "Gd", "K0", "K", "P", "X", "Y", "alpha", "beta", "lmi_residual", "n_tilde",
}
ALL_CONFIGS = sorted(CONFIGS.glob("*.yaml"))


def _assert_bad_input(result, out: Path, expected: list[str]) -> str:
    assert result.exit_code == 2, (result.exit_code, result.stdout, result.stderr)
    err = result.stderr
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    for text in expected:
        assert text in lines[0], f"{text!r} not in {lines[0]!r}"
    assert "Traceback" not in result.stdout + err
    assert not out.exists(), "a failing command must not create its output directory"
    return lines[0]


def _run(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "homdisc_cli.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=300,
    )


# ---------------------------------------------------------------------------
# bad input


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_design_bad_spec_exit_2_one_line(case, write_spec, cli, tmp_path):
    spec, expected = BAD_SPECS[case]
    path = write_spec(spec, case=case)
    out = tmp_path / "out"
    _assert_bad_input(cli("design", path, "-o", out), out, [str(path), *expected])


def test_design_missing_file(cli, tmp_path):
    out = tmp_path / "out"
    _assert_bad_input(cli("design", tmp_path / "missing.yaml", "-o", out), out, ["no such file"])


def test_design_error_from_core_writes_nothing(write_spec, cli, tmp_path):
    """X, Y that load fine but grossly violate the LMI: a DesignError, exit 2, no output."""
    s = yaml.safe_load((CONFIGS / "paper_si_ft.yaml").read_text())
    s["design"]["X"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    s["design"]["Y"] = [[1.0, 2.0, 3.0]]
    out = tmp_path / "out"
    _assert_bad_input(cli("design", write_spec(s), "-o", out), out, ["design"])


def test_design_out_is_a_file(cli, tmp_path):
    out = tmp_path / "out"
    out.write_text("not a dir")
    r = cli("design", CONFIGS / "paper_si_ft.yaml", "-o", out)
    assert r.exit_code == 2
    assert r.stderr.strip().splitlines() == [f"error: {out}: exists and is not a directory"]
    assert out.read_text() == "not a dir"


def test_usage_errors_exit_2(cli, tmp_path):
    assert cli("design").exit_code == 2  # missing SPEC
    assert cli("design", CONFIGS / "paper_si_ft.yaml", "--bogus").exit_code == 2
    assert cli("no-such-command").exit_code == 2
    assert not (tmp_path / "out").exists()


def test_subprocess_bad_yaml_no_traceback(tmp_path):
    """A true end-to-end call: the real entry point, real stderr."""
    p = tmp_path / "bad.yaml"
    p.write_text("A: [[0, 1], [0, 0]\nB: [\n")
    r = _run("design", str(p), "-o", str(tmp_path / "out"))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and r.stderr.startswith(f"error: {p}: invalid YAML")
    assert "Traceback" not in r.stdout + r.stderr
    assert not (tmp_path / "out").exists()


def test_subprocess_python_tag(tmp_path):
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.yaml"
    p.write_text(f"!!python/object/apply:os.system ['touch {marker}']\n")
    r = _run("design", str(p), "-o", str(tmp_path / "out"))
    assert r.returncode == 2 and "unsupported YAML tag" in r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert not marker.exists() and not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------
# success


def test_version(cli):
    r = cli("--version")
    assert r.exit_code == 0 and r.stdout.strip() == f"homdisc {__version__}"


def test_no_args_shows_help(cli):
    r = cli()
    assert "Usage" in r.stdout + r.stderr and "design" in r.stdout + r.stderr


def test_design_paper_si_ft(cli, tmp_path):
    out = tmp_path / "tmp"
    r = cli("design", CONFIGS / "paper_si_ft.yaml", "-o", out)
    assert r.exit_code == 0, r.stderr
    g = json.loads((out / "gains.json").read_text())
    assert GAINS_KEYS <= set(g)
    np.testing.assert_allclose(g["Gd"], np.diag([1.5, 1.25, 1.0]), atol=1e-9)
    np.testing.assert_allclose(g["G0"], -np.diag([2.0, 1.0, 0.0]), atol=1e-9)
    assert g["mu"] == -0.25 and g["rho"] == 1.0 and g["n_tilde"] == 3
    assert g["name"] == "paper-si-ft"
    X, P = np.array(g["X"]), np.array(g["P"])
    np.testing.assert_allclose(X @ P, np.eye(3), atol=1e-8)
    np.testing.assert_allclose(np.array(g["K"]), np.array(g["Y"]) @ P, rtol=1e-8, atol=1e-8)
    assert X[0, 0] == pytest.approx(1.0)  # x11 normalization
    # the paper's rounded X, Y: within rounding of the printed values
    np.testing.assert_allclose(X, load_spec(CONFIGS / "paper_si_ft.yaml").X_array(), atol=1e-3)
    assert g["lmi_residual"] < 1e-6
    assert 0 < g["beta"] <= g["alpha"]
    # yaml has the same content
    gy = yaml.safe_load((out / "gains.yaml").read_text())
    assert gy.keys() == g.keys()
    np.testing.assert_allclose(gy["K"], g["K"], rtol=1e-15)
    # summary table on stdout
    assert "diag(1.5, 1.25, 1)" in r.stdout
    assert "gains.json" in r.stdout
    # no temp files left behind
    assert sorted(p.name for p in out.iterdir()) == [".homdisc-manifest.json", "frozen.yaml",
                                                     "gains.json", "gains.yaml"]


def test_design_overwrites_previous_output(cli, tmp_path):
    out = tmp_path / "o"
    assert cli("design", CONFIGS / "paper_remark_n2.yaml", "-o", out).exit_code == 0
    assert cli("design", CONFIGS / "paper_remark_n2_mu_half.yaml", "-o", out).exit_code == 0
    assert json.loads((out / "gains.json").read_text())["mu"] == -0.5


def test_design_failure_keeps_previous_output(cli, write_spec, tmp_path):
    out = tmp_path / "o"
    assert cli("design", CONFIGS / "paper_remark_n2.yaml", "-o", out).exit_code == 0
    before = (out / "gains.json").read_text()
    assert cli("design", write_spec(chain3(rho=-1)), "-o", out).exit_code == 2
    assert (out / "gains.json").read_text() == before


@pytest.mark.parametrize("config", ALL_CONFIGS, ids=[p.stem for p in ALL_CONFIGS])
def test_every_shipped_config_designs(config, cli, tmp_path):
    spec = load_spec(config)
    out = tmp_path / "out"
    r = cli("design", config, "-o", out)
    assert r.exit_code == 0, r.stderr
    g = json.loads((out / "gains.json").read_text())
    if spec.is_multi:
        assert len(g["blocks"]) == len(spec.block_sizes)
        for b in g["blocks"]:
            assert GAINS_KEYS <= set(b)
        return
    assert GAINS_KEYS <= set(g)
    mu = spec.mu_values[0]
    Gd = np.array(g["Gd"])
    np.testing.assert_allclose(Gd, np.eye(spec.n) + mu * np.array(g["G0"]), atol=1e-9)
    assert np.linalg.eigvalsh(np.array(g["X"])).min() > 0
    assert g["lmi_residual"] < 1e-6
    assert g["n_tilde"] == spec.n_tilde


def test_remark_n2_gains(cli, tmp_path):
    r = cli("design", CONFIGS / "paper_remark_n2.yaml", "-o", tmp_path)
    assert r.exit_code == 0, r.stderr
    g = json.loads((tmp_path / "gains.json").read_text())
    np.testing.assert_allclose(g["Gd"], np.diag([2.0, 1.0]), atol=1e-12)
    np.testing.assert_allclose(g["X"], [[1, -4], [-4, 63]], atol=1e-9)
    np.testing.assert_allclose(g["Y"], [[-39, -126]], atol=1e-9)


def test_subprocess_design_end_to_end(tmp_path):
    r = _run("design", str(CONFIGS / "paper_si_ft.yaml"), "-o", "out", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    g = json.loads((tmp_path / "out" / "gains.json").read_text())
    np.testing.assert_allclose(np.diag(g["Gd"]), [1.5, 1.25, 1.0], atol=1e-9)


def test_schema_stdout_and_file(cli, tmp_path):
    r = cli("schema")
    assert r.exit_code == 0
    sch = json.loads(r.stdout)
    assert "simulation" in sch["properties"]
    f = tmp_path / "sub" / "schema.json"
    r = cli("schema", "-o", f)
    assert r.exit_code == 0
    assert json.loads(f.read_text()) == sch


def test_readme_first_lines():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert lines[0].startswith('pip install -e ".[dev]" && homdisc ')
    assert lines[1] == "python -m pytest"
    assert all(Path(ROOT, w).exists() for w in lines[0].split() if w.startswith("configs/"))
