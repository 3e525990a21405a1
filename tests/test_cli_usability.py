"""Issue 11 (usability), the command line: common options on every command, comma lists,
--set, frozen designs chained through a directory, --gains, exit-1 lines, schema -o DIR,
batch messages and sweep plots."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CONFIGS, ROOT, chain3

FT = CONFIGS / "paper_si_ft.yaml"
COMMANDS = ("design", "certify", "simulate", "batch", "schema", "export")


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_takes_the_common_options(cli, command):
    r = cli(command, "--help")
    assert r.exit_code == 0
    for opt in ("--quiet", "--no-progress", "--json"):
        assert opt in r.stdout, (command, opt)
    if command != "schema":
        assert "--set" in r.stdout


def test_design_certify_simulate_chain_through_the_design_directory(cli, tmp_path):
    spec = tmp_path / "plant.yaml"
    spec.write_text((CONFIGS / "sdp_chain3_fxt.yaml").read_text())
    out = tmp_path / "out"
    r = cli("design", spec, "-o", out, "--quiet")
    assert r.exit_code == 0 and r.stdout == ""
    assert (out / "frozen.yaml").is_file()
    r = cli("certify", out, "-o", out / "cert", "--delta-points", 10, "--sphere-points", 20,
            "--json")
    assert r.exit_code == 0, r.stderr
    cert = json.loads(r.stdout)  # --json: the summary alone on stdout
    gains = json.loads((out / "gains.json").read_text())
    assert cert["spec_path"] == str(out / "frozen.yaml")
    np.testing.assert_allclose(cert["K"], gains["K"], rtol=1e-9)
    r = cli("simulate", out, "-o", out / "sim", "--explicit-vs-consistent", "--json",
            "--set", "simulation.t_final=1.5")
    assert r.exit_code == 0, r.stderr
    summ = json.loads(r.stdout)
    assert list(summ["schemes"]) == ["explicit", "consistent"]
    assert summ["t_final"] == 1.5 and summ["overrides"] == ["simulation.t_final=1.5"]
    np.testing.assert_allclose(summ["K"], gains["K"], rtol=1e-9)


def test_comma_lists_and_overlay(cli, tmp_path):
    r = cli("simulate", FT, "-o", tmp_path / "o", "-s", "full,consistent", "-s", "explicit",
            "--overlay", "--set", "simulation.t_final=1", "--no-progress")
    assert r.exit_code == 0, r.stderr
    summ = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert list(summ["schemes"]) == ["full", "consistent", "explicit"]
    assert "T(x0)" in r.stdout  # the theory's settling time beside the measured ones
    r = cli("simulate", FT, "-o", tmp_path / "p", "-s", "consistent,implicit")
    assert r.exit_code == 2 and "implicit" in r.stderr


def test_set_is_validated_like_the_file(cli, tmp_path):
    r = cli("simulate", FT, "-o", tmp_path / "o", "--set", "simulation.t_final=-3")
    assert r.exit_code == 2
    assert r.stderr.startswith(f"error: {FT}: simulation.t_final")
    assert not (tmp_path / "o").exists()
    r = cli("design", FT, "-o", tmp_path / "o", "--set", "rh0=1")
    assert r.exit_code == 2 and "rh0" in r.stderr


def test_gains_option_checks_the_spec(cli, tmp_path, write_spec):
    p = write_spec(chain3(mu=-0.5))
    out = tmp_path / "d"
    assert cli("design", p, "-o", out, "--quiet").exit_code == 0
    r = cli("simulate", p, "-o", tmp_path / "s", "-s", "consistent", "--gains",
            out / "gains.json", "--quiet")
    assert r.exit_code == 0, r.stderr
    summ = json.loads((tmp_path / "s" / "summary.json").read_text())
    assert summ["gains_path"] == str(out / "gains.json")
    r = cli("certify", FT, "-o", tmp_path / "c", "--gains", out / "gains.json")
    assert r.exit_code == 2
    assert r.stderr.startswith(f"error: {out / 'gains.json'}: mu:")


def test_certify_exit_1_line_names_the_file_and_is_not_an_error(cli, tmp_path):
    r = cli("certify", FT, "-o", tmp_path / "c", "--delta-points", 10, "--sphere-points", 20,
            "--k-max", 1, "--quiet")
    assert r.exit_code == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1
    assert not lines[0].startswith("error")
    assert lines[0].startswith(f"{FT}: ") and "does not hold" in lines[0]


def test_schema_into_a_directory(cli, tmp_path):
    r = cli("schema", "-o", tmp_path)
    assert r.exit_code == 0, r.stderr
    target = tmp_path / "homdisc.schema.json"
    assert json.loads(target.read_text())["title"] == "homdisc spec"
    assert r.stdout.strip() == f"wrote {target}"
    assert ".tmp" not in r.stdout + r.stderr
    r = cli("schema", "-o", tmp_path / "x.json", "--quiet")
    assert r.exit_code == 0 and r.stdout == ""


def test_batch_does_not_repeat_the_stage_name(tmp_path, write_spec):
    from homdisc_cli.batch import run_batch

    # a certify request over the resource limits (refused by the certify stage)
    p = write_spec(chain3(certify={"delta_points": 100000, "sphere_points": 1000000}),
                   name="bad.yaml")
    res = run_batch([p], tmp_path / "b", stages="certify", jobs=1, progress=False)
    err = res["cases"][0]["error"]
    assert err.startswith("certify: ") and "certify: certify:" not in err


def test_batch_sweep_plots_each_metric(tmp_path, monkeypatch):
    from homdisc_cli.batch import sweep_plots

    rows = [
        {"name": f"c{i}", "status": "ok", "params": {"mu": mu, "h": h}, "k_star": 2,
         "kstar_worst": 0.9 + 0.01 * i, "kstar_margin": 0.05 - 0.01 * i,
         "r_star": 1.0 + mu, "lmi_residual": 1e-16,
         "settling_time": {"consistent": 4.0 + i, "explicit": None}}
        for i, (mu, h) in enumerate([(-0.5, 0.05), (-0.25, 0.05), (-0.5, 0.1), (-0.25, 0.1)])
    ]
    figs = dict(sweep_plots.sweep_figures(rows))
    assert set(figs) == {"sweep_mu.png", "sweep_h.png"}
    fig = figs["sweep_mu.png"]
    titles = [a.get_title() for a in fig.axes if a.get_visible()]
    assert any("settling time of consistent" in t for t in titles)
    ax = next(a for a in fig.axes if a.get_title().startswith("worst"))
    lines = ax.get_lines()
    assert len(lines) == 2  # one line per h
    assert any(a.get_title().startswith("normalized margin") for a in fig.axes)
    np.testing.assert_allclose(sorted(lines[0].get_xdata()), [-0.5, -0.25])
    assert sweep_plots.sweep_figures([{**rows[0], "params": {}}]) == []


def test_batch_takes_a_design_directory(cli, tmp_path, write_spec):
    from homdisc_cli.batch.discovery import discover

    p = write_spec(chain3(mu=-0.5))
    out = tmp_path / "d"
    assert cli("design", p, "-o", out, "--quiet").exit_code == 0
    found = discover([out])
    assert [f[1] for f in found] == [out / "frozen.yaml"]  # not gains.yaml


def test_tune_takes_the_common_options(cli):
    r = cli("tune", "--help")
    for opt in ("--set", "--json", "--quiet", "--allow-large", "--no-progress", "--budget"):
        assert opt in r.stdout


def test_flags_show_no_value_type(cli):
    r = cli("simulate", "--help")
    line = next(ln for ln in r.stdout.splitlines() if "--overlay" in ln)
    assert "<bool>" not in line


@pytest.mark.parametrize("args, text", [
    (["certify", "--frobnicate"], "No such option: --frobnicate"),
    (["simulate", "configs/paper_si_ft.yaml", "--runs", "0"], "--runs"),
    (["frob"], "No such command"),
])
def test_usage_errors_are_one_line(args, text):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "homdisc_cli.cli", *args], cwd=ROOT,
                       capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and text in lines[0], r.stderr
    assert "Traceback" not in r.stderr and "╭" not in r.stderr


def test_cli_names_flags_where_the_app_layer_names_parameters(cli, tmp_path):
    r = cli("simulate", CONFIGS / "paper_si_ft.yaml", "-o", tmp_path / "o", "--t-final",
            "0.001")
    assert r.exit_code == 2 and "--t-final:" in r.stderr
    import homdisc_cli as hd

    with pytest.raises(hd.SpecError, match="^t_final:"):
        hd.simulate(CONFIGS / "paper_si_ft.yaml", "consistent", t_final=-1)


def test_tables_follow_the_terminal_width(tmp_path):
    """COLUMNS sets the width of the tables (rich reads it; nothing fixes a width)."""
    import os
    import subprocess
    import sys

    def table(cols, out):
        env = dict(os.environ, COLUMNS=str(cols))
        p = subprocess.run([sys.executable, "-m", "homdisc_cli", "design",
                            str(CONFIGS / "sdp_chain4_ft.yaml"), "-o", str(tmp_path / out)],
                           env=env, capture_output=True, text=True, check=True)
        return [ln for ln in p.stdout.splitlines() if ln[:1] in "┌│└├"]

    narrow, wide = table(60, "a"), table(140, "b")
    assert narrow and max(len(ln) for ln in narrow) <= 60
    k_rows = [ln for ln in wide if ln.startswith("│ K ")]
    assert k_rows and k_rows[0].count(",") == 3  # the 4 gains on one line when it is wide
    assert len(narrow) > len(wide)  # ... and wrapped when it is narrow


def test_certify_names_the_proofs_precision_bits(cli):
    """certify's working precision is --bits (export's --precision is double|single); the
    0.2 spelling --precision is still accepted but not shown."""
    r = cli("certify", "--help")
    assert "--bits" in r.output and "--precision" not in r.output
