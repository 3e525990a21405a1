"""homdisc batch: discovery, sweeps, stages, reports (JUnit / CSV / MD), exit codes, executors."""

from __future__ import annotations

import csv
import io
import json
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from conftest import chain3  # noqa: E402

from homdisc_cli import batch as B
from homdisc_cli.errors import HomdiscError, SpecError

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

GOOD_FT = """\
name: good-ft
A: [[0, 1], [0, 0]]
B: [[0], [1]]
mu: -1.0
rho: 2.0
h: 0.05
design:
  X: [[1.0, -4.0], [-4.0, 63.0]]
  Y: [[-39.0, -126.0]]
simulation:
  x0: [1, 0]
  t_final: 1.0
certify: {delta_points: 8, sphere_points: 40, k_max: 3}
"""

GOOD_HALF = GOOD_FT.replace("name: good-ft", "name: good-half").replace(
    "mu: -1.0", "mu: -0.5"
).replace("[[1.0, -4.0], [-4.0, 63.0]]", "[[1.0, -3.0], [-3.0, 32.8125]]").replace(
    "[[-39.0, -126.0]]", "[[-17.8125, -65.625]]"
)

BROKEN = GOOD_FT.replace("name: good-ft", "name: broken").replace("rho: 2.0", "rho: 2.0\nrhoo: 1")


def _write(d: Path, name: str, text: str) -> Path:
    p = d / name
    p.write_text(text, encoding="utf-8")
    return p


@pytest.fixture
def specs(tmp_path: Path) -> Path:
    d = tmp_path / "configs"
    d.mkdir()
    _write(d, "a_good.yaml", GOOD_FT)
    _write(d, "b_good.yml", GOOD_HALF)
    _write(d, "c_broken.yaml", BROKEN)
    _write(d, "notes.txt", "not a spec")
    return d


def _junit(out: Path) -> ET.Element:
    return ET.parse(out / "junit.xml").getroot()


def _testcases(root: ET.Element) -> list[ET.Element]:
    return root.findall("./testsuite/testcase")


# ----------------------------------------------------------------------------
# the brief's acceptance case: 2 good + 1 broken


def test_two_good_one_broken_design(specs: Path, tmp_path: Path):
    out = tmp_path / "out"
    res = B.run_batch([specs], out, stages="design", jobs=1, progress=False)
    assert res.exit_code == 2
    root = _junit(out)
    cases = _testcases(root)
    assert len(cases) == 3
    assert [c.get("name") for c in cases] == ["good-ft", "good-half", "broken"]
    errors = [c for c in cases if c.find("error") is not None]
    assert len(errors) == 1 and errors[0].get("name") == "broken"
    assert "rhoo" in errors[0].find("error").get("message")
    assert not any(c.find("failure") is not None for c in cases)
    ts = root.find("testsuite")
    assert (ts.get("tests"), ts.get("errors"), ts.get("failures")) == ("3", "1", "0")
    # per-case outputs; the broken case has its row but no gains
    assert (out / "good-ft" / "gains.json").is_file()
    assert (out / "good-half" / "gains.yaml").is_file()
    assert (out / "good-ft" / "spec.yaml").is_file()
    assert not (out / "broken" / "gains.json").exists()
    row = json.loads((out / "broken" / "case.json").read_text())
    assert row["status"] == "error" and row["stages"]["design"]["status"] == "skipped"
    # summaries
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"]["cases"] == 3
    assert (summary["totals"]["ok"], summary["totals"]["error"]) == (2, 1)
    rows = list(csv.DictReader(io.StringIO((out / "summary.csv").read_text())))
    assert [r["status"] for r in rows] == ["ok", "ok", "error"]
    md = (out / "summary.md").read_text()
    assert "| good-ft | ok |" in md and "| broken | error:" in md


def test_all_good_exits_zero_and_stages_select_outputs(specs: Path, tmp_path: Path):
    (specs / "c_broken.yaml").unlink()
    out = tmp_path / "out"
    res = B.run_batch([specs / "a_good.yaml"], out, stages="design", jobs=1, progress=False)
    assert res.exit_code == 0
    files = {p.name for p in (out / "good-ft").iterdir()}
    assert {"gains.json", "gains.yaml", "spec.yaml", "case.json"} <= files
    assert "certificate.json" not in files and not any(f.startswith("trajectory") for f in files)
    assert list(res["cases"][0]["stages"]) == ["design"]


def test_parse_stages():
    assert B.parse_stages(None) == ["design", "certify", "simulate"]
    assert B.parse_stages("simulate, design") == ["design", "simulate"]  # run order
    assert B.parse_stages(["certify"]) == ["certify"]
    with pytest.raises(SpecError, match="unknown stage"):
        B.parse_stages("design,plot")
    with pytest.raises(SpecError):
        B.parse_stages(" , ")


def test_bad_jobs_and_output_are_usage_errors(specs: Path, tmp_path: Path):
    with pytest.raises(SpecError, match="jobs:"):
        B.run_batch([specs], tmp_path / "o", stages="design", jobs=0, progress=False)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(HomdiscError, match="not a directory"):
        B.run_batch([specs], f, stages="design", jobs=1, progress=False)


# ----------------------------------------------------------------------------
# discovery


def test_discover_files_dirs_globs(specs: Path, tmp_path: Path):
    found = B.discover([specs])
    assert [Path(p).name for _, p, _ in found] == ["a_good.yaml", "b_good.yml", "c_broken.yaml"]
    # glob + explicit duplicate are deduplicated, order kept
    found = B.discover([str(specs / "*.yaml"), specs / "a_good.yaml"])
    assert [Path(p).name for _, p, _ in found] == ["a_good.yaml", "c_broken.yaml"]
    # recursive glob
    sub = specs / "sub"
    sub.mkdir()
    _write(sub, "deep.yaml", GOOD_FT)
    found = B.discover([str(specs / "**" / "deep.yaml")])
    assert [Path(p).name for _, p, _ in found] == ["deep.yaml"]
    # missing path, empty glob and empty directory become error entries
    empty = tmp_path / "empty"
    empty.mkdir()
    found = B.discover([tmp_path / "nope.yaml", str(tmp_path / "*.nothing"), empty])
    assert all(p is None and err for _, p, err in found)
    assert len(found) == 3


def test_missing_paths_and_bad_yaml_are_error_cases(specs: Path, tmp_path: Path):
    _write(specs, "d_badyaml.yaml", "A: [[0, 1], [0, 0]\nB: {")
    _write(specs, "e_dup.yaml", GOOD_FT + "h: 0.1\n")
    out = tmp_path / "out"
    res = B.run_batch([specs, tmp_path / "missing.yaml"], out, stages="design", jobs=1,
                      progress=False)
    by = {r["name"]: r for r in res["cases"]}
    assert by["d_badyaml"]["status"] == "error" and "invalid YAML" in by["d_badyaml"]["error"]
    assert by["e_dup"]["status"] == "error" and "duplicate key" in by["e_dup"]["error"]
    missing = [r for r in res["cases"] if "missing.yaml" in r["name"]]
    assert missing and missing[0]["status"] == "error"
    assert "no such file" in missing[0]["error"]
    assert res.exit_code == 2
    assert len(_testcases(_junit(out))) == 6


def test_no_cases_is_exit_2(tmp_path: Path):
    """Nothing to run is a usage error (exit 2) that writes nothing (issue 20 item 9)."""
    from homdisc_cli.errors import SpecError

    with pytest.raises(SpecError, match="no spec files to run.*matches no file"):
        B.run_batch([str(tmp_path / "*.yaml")], tmp_path / "out", stages="design", jobs=1,
                    progress=False)
    assert not (tmp_path / "out").exists()


def test_duplicate_names_get_unique_dirs(specs: Path, tmp_path: Path):
    _write(specs, "z_same.yaml", GOOD_FT)  # also named good-ft
    cases = B.make_cases([specs / "a_good.yaml", specs / "z_same.yaml"])
    assert [c["name"] for c in cases] == ["good-ft", "good-ft-2"]
    assert [c["dir"] for c in cases] == ["good-ft", "good-ft-2"]
    assert cases[1]["data"]["name"] == "good-ft-2"


# ----------------------------------------------------------------------------
# sweeps


def _data(text: str = GOOD_FT):
    return yaml.safe_load(text)


def test_sweep_names_and_count():
    d = _data()
    d["mu"] = {"sweep": [-1, -0.5, -0.25]}
    d["h"] = {"sweep": [0.05, 0.1]}
    out = B.expand_sweeps(d, "good-ft")
    assert len(out) == 6
    names = [n for n, _, _ in out]
    assert names[0] == "good-ft[mu=-1,h=0.05]"
    assert names[1] == "good-ft[mu=-1,h=0.1]"  # the first marker varies slowest
    assert names[-1] == "good-ft[mu=-0.25,h=0.1]"
    assert len(set(names)) == 6
    name, data, params = out[3]
    assert data["mu"] == -0.5 and data["h"] == 0.1 and data["name"] == name
    assert params == {"mu": -0.5, "h": 0.1}
    assert d["mu"] == {"sweep": [-1, -0.5, -0.25]}  # input untouched
    assert B.dir_name("good-ft[mu=-0.5,h=0.1]") == "good-ft_mu=-0.5_h=0.1"


def test_sweep_nested_lists_groups_and_ranges():
    d = _data()
    d["simulation"]["x0"] = [{"sweep": [1, 10]}, 0]
    d["simulation"]["t_final"] = {"sweep": [1.0, 2.0], "group": "T"}
    d["certify"]["k_max"] = {"sweep": [3, 5], "group": "T"}
    d["h"] = {"sweep": {"start": 0.01, "stop": 0.1, "num": 3, "scale": "log"}}
    out = B.expand_sweeps(d, "s")
    assert len(out) == 2 * 2 * 3  # x0[0] × zipped (t_final, k_max) × h
    first = out[0][0]
    assert first == "s[h=0.01,x0[0]=1,t_final=1.0,k_max=3]"  # document order
    zipped = {(dd["simulation"]["t_final"], dd["certify"]["k_max"]) for _, dd, _ in out}
    assert zipped == {(1.0, 3), (2.0, 5)}
    hs = sorted({dd["h"] for _, dd, _ in out})
    assert hs == pytest.approx([0.01, (0.01 * 0.1) ** 0.5, 0.1], rel=1e-11)
    lin = B.expand_sweeps({"a": {"sweep": {"start": 0, "stop": 1, "num": 5}}}, "x")
    assert [dd["a"] for _, dd, _ in lin] == [0, 0.25, 0.5, 0.75, 1]


def test_sweep_colliding_labels_use_full_paths():
    d = {"design": {"k": {"sweep": [1, 2]}}, "certify": {"k": {"sweep": [3]}}}
    names = [n for n, _, _ in B.expand_sweeps(d, "c")]
    assert names == ["c[design.k=1,certify.k=3]", "c[design.k=2,certify.k=3]"]


@pytest.mark.parametrize(
    "marker, msg",
    [
        ({"sweep": []}, "non-empty"),
        ({"sweep": 3}, "non-empty"),
        ({"sweep": [1], "zip": "a"}, "unknown key"),
        ({"sweep": [{"sweep": [1]}]}, "nested"),
        ({"sweep": {"start": 0, "stop": 1}}, "missing num"),
        ({"sweep": {"start": 0, "stop": 1, "num": 2, "scale": "log"}}, "start, stop > 0"),
        ({"sweep": {"start": 0, "stop": 1, "num": 0}}, "num"),
    ],
)
def test_bad_sweep_markers(marker, msg):
    d = _data()
    d["h"] = marker
    with pytest.raises(SpecError, match=msg):
        B.expand_sweeps(d, "x")


def test_group_length_mismatch_and_case_limit(monkeypatch):
    d = _data()
    d["h"] = {"sweep": [0.1, 0.2], "group": "g"}
    d["rho"] = {"sweep": [1, 2, 3], "group": "g"}
    with pytest.raises(SpecError, match="equal lengths"):
        B.expand_sweeps(d, "x")
    monkeypatch.setattr(B.sweeps, "MAX_CASES", 5)
    d = _data()
    d["h"] = {"sweep": [0.1, 0.2, 0.3]}
    d["rho"] = {"sweep": [1, 2]}
    with pytest.raises(SpecError, match="6 cases"):
        B.expand_sweeps(d, "x")


def test_sweep_file_runs_each_case_and_invalid_value_is_one_error(tmp_path: Path):
    text = GOOD_FT.replace("rho: 2.0", "rho: {sweep: [2.0, -1.0]}")
    d = tmp_path / "c"
    d.mkdir()
    _write(d, "sw.yaml", text)
    out = tmp_path / "out"
    res = B.run_batch([d], out, stages="design", jobs=1, progress=False)
    by = {r["name"]: r for r in res["cases"]}
    assert set(by) == {"good-ft[rho=2.0]", "good-ft[rho=-1.0]"}
    assert by["good-ft[rho=2.0]"]["status"] == "ok"
    assert by["good-ft[rho=-1.0]"]["status"] == "error"
    assert "rho" in by["good-ft[rho=-1.0]"]["error"]
    assert by["good-ft[rho=2.0]"]["params"] == {"rho": 2.0}
    assert (out / "good-ft_rho=2.0" / "gains.json").is_file()
    spec_run = yaml.safe_load((out / "good-ft_rho=2.0" / "spec.yaml").read_text())
    assert spec_run["rho"] == 2.0 and spec_run["name"] == "good-ft[rho=2.0]"
    assert res.exit_code == 2


def test_malformed_sweep_in_file_is_an_error_case(tmp_path: Path):
    d = tmp_path / "c"
    d.mkdir()
    _write(d, "sw.yaml", GOOD_FT.replace("h: 0.05", "h: {sweep: []}"))
    _write(d, "ok.yaml", GOOD_FT.replace("good-ft", "ok"))
    res = B.run_batch([d], tmp_path / "out", stages="design", jobs=1, progress=False)
    by = {r["name"]: r for r in res["cases"]}
    assert by["good-ft"]["status"] == "error" and "sweep" in by["good-ft"]["error"]
    assert by["ok"]["status"] == "ok"


# ----------------------------------------------------------------------------
# stage results, failures and crashes (stage functions replaced)


def _fake_stages(monkeypatch, certify_code=0, simulate_diverged=False, raise_in=None):
    from homdisc_cli.app.runs import CertifyRun, DesignRun, SimulateRun

    def fake(stage):
        def fn(spec, out_dir, options):
            if stage == raise_in:
                raise ZeroDivisionError("boom")
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            (Path(out_dir) / f"{stage}.txt").write_text(stage)
            if stage == "certify":
                return CertifyRun("x", {"verdict": "holds" if certify_code == 0 else "fails",
                                        "holds": certify_code == 0,
                                        "kstar": {"found": 2, "margin": 0.5},
                                        "k1": {"holds": False}})
            if stage == "simulate":
                return SimulateRun("x", {"schemes": {
                    "explicit": {"settling_time": None, "diverged": simulate_diverged},
                    "consistent": {"settling_time": 0.5, "diverged": False}}},
                    fail_on_divergence=options.fail_on_divergence)
            return DesignRun("x", {"lmi_residual": 0.0})
        return fn

    for stage in B.STAGES:
        monkeypatch.setitem(B.worker.STAGE_FUNCS, stage, fake(stage))


def test_certificate_failure_is_exit_1_and_junit_failure(specs: Path, tmp_path: Path,
                                                        monkeypatch):
    (specs / "c_broken.yaml").unlink()
    _fake_stages(monkeypatch, certify_code=1)
    out = tmp_path / "out"
    res = B.run_batch([specs], out, jobs=1, progress=False)
    assert res.exit_code == 1
    cases = _testcases(_junit(out))
    assert len(cases) == 2
    assert all(c.find("failure") is not None for c in cases)
    assert "certificate does not hold" in cases[0].find("failure").get("message")
    row = res["cases"][0]
    assert row["k_star"] == 2 and row["kstar_margin"] == 0.5 and row["verdict"] == "fails"
    assert row["holds"] is False and row["k1_holds"] is False
    assert "| good-ft | failed: certificate does not hold" in (out / "summary.md").read_text()
    assert "does not hold |" in (out / "summary.md").read_text()
    assert row["settling_time"] == {"explicit": None, "consistent": 0.5}
    assert (out / "good-ft" / "certify.txt").is_file()  # stage files come back
    # simulate still ran after the failed certificate
    assert row["stages"]["simulate"]["status"] == "ok"
    rows = list(csv.DictReader(io.StringIO((out / "summary.csv").read_text())))
    assert rows[0]["settling_consistent"] == "0.5" and rows[0]["k_star"] == "2"
    assert rows[0]["diverged_explicit"] == "false"


def test_divergence_fails_only_with_flag(specs: Path, tmp_path: Path, monkeypatch):
    (specs / "c_broken.yaml").unlink()
    _fake_stages(monkeypatch, simulate_diverged=True)
    res = B.run_batch([specs], tmp_path / "o1", jobs=1, progress=False)
    assert res.exit_code == 0
    assert "explicit" in (tmp_path / "o1" / "summary.md").read_text()
    res = B.run_batch([specs], tmp_path / "o2", jobs=1, progress=False, fail_on_divergence=True)
    assert res.exit_code == 1
    assert res["cases"][0]["failure"] == "divergence: explicit"


def test_stage_crash_is_error_with_traceback_and_batch_goes_on(specs: Path, tmp_path: Path,
                                                              monkeypatch):
    (specs / "c_broken.yaml").unlink()
    _fake_stages(monkeypatch, raise_in="certify")
    out = tmp_path / "out"
    res = B.run_batch([specs], out, jobs=1, progress=False)
    assert res.exit_code == 2
    assert [r["status"] for r in res["cases"]] == ["error", "error"]
    row = res["cases"][0]
    assert row["stages"]["design"]["status"] == "ok"
    assert row["stages"]["certify"]["status"] == "error"
    # the stages are independent (each designs from the spec): simulate still runs
    assert row["stages"]["simulate"]["status"] == "ok"
    assert "ZeroDivisionError" in row["traceback"]
    err = _testcases(_junit(out))[0].find("error")
    assert "internal error" in err.get("message") and "ZeroDivisionError" in err.text
    assert (out / "good-ft" / "design.txt").is_file()  # the finished stage's files are kept


def test_rerun_replaces_case_directory(specs: Path, tmp_path: Path, monkeypatch):
    (specs / "c_broken.yaml").unlink()
    out = tmp_path / "out"
    _fake_stages(monkeypatch)
    B.run_batch([specs], out, jobs=1, progress=False)
    assert (out / "good-ft" / "simulate.txt").is_file()
    B.run_batch([specs], out, stages="design", jobs=1, progress=False)
    assert not (out / "good-ft" / "simulate.txt").exists()


# ----------------------------------------------------------------------------
# the real stages (when the certify / simulate apps exist)


def test_real_stages_one_case(tmp_path: Path):
    d = tmp_path / "c"
    d.mkdir()
    _write(d, "one.yaml", GOOD_FT.replace("t_final: 1.0", "t_final: 1.0\n  schemes: [consistent]"))
    out = tmp_path / "out"
    res = B.run_batch([d], out, stages="certify,simulate", jobs=1, progress=False)
    row = res["cases"][0]
    assert row["status"] == "ok", row
    assert res.exit_code == 0
    assert row["holds"] is True and row["k_star"] == 1  # the Remark: k* = 1
    assert set(row["settling_time"]) == {"consistent"}
    assert row["diverged"] == {"consistent": False}
    files = {p.name for p in (out / "good-ft").iterdir()}
    assert {"certificate.json", "lambda_min.csv", "summary.json",
            "trajectory_consistent.csv"} <= files
    assert "gains.json" not in files  # design stage not selected


@pytest.mark.slow
def test_all_stages_real(specs: Path, tmp_path: Path):
    out = tmp_path / "out"
    res = B.run_batch([specs], out, jobs=1, progress=False)
    assert res.exit_code == 2  # the broken spec
    by = {r["name"]: r for r in res["cases"]}
    good = by["good-ft"]
    assert good["status"] in ("ok", "failed")
    assert set(good["stages"]) == {"design", "certify", "simulate"}
    assert (out / "good-ft" / "certificate.json").is_file()
    assert (out / "good-ft" / "summary.json").is_file()
    assert good["verdict"] is not None and isinstance(good["holds"], bool)
    assert (good["status"] == "ok") == good["holds"]
    assert "consistent" in good["settling_time"]


# ----------------------------------------------------------------------------
# executors


def test_process_pool(specs: Path, tmp_path: Path):
    out = tmp_path / "out"
    res = B.run_batch([specs], out, stages="design", jobs=2, progress=False)
    assert res.exit_code == 2
    assert [r["status"] for r in res["cases"]] == ["ok", "ok", "error"]  # input order kept
    assert res["totals"]["jobs"] == 2
    assert len(_testcases(_junit(out))) == 3


def test_dask_missing_is_a_clear_error(specs: Path, tmp_path: Path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(HomdiscError, match=r"homdisc\[dask\]"):
        B.run_batch([specs], tmp_path / "out", stages="design", scheduler="tcp://x:1",
                    progress=False)


def test_dask_local_cluster(specs: Path, tmp_path: Path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1,
                                  dashboard_address=":0") as cluster:
        out = tmp_path / "out"
        res = B.run_batch([specs], out, stages="design", scheduler=cluster.scheduler_address,
                          progress=False)
    assert res.exit_code == 2
    assert [r["status"] for r in res["cases"]] == ["ok", "ok", "error"]
    assert res["totals"]["scheduler"] == cluster.scheduler_address
    assert (out / "good-ft" / "gains.json").is_file()
    assert len(_testcases(_junit(out))) == 3


# ----------------------------------------------------------------------------
# CLI


def test_cli_batch(specs: Path, tmp_path: Path):
    from typer.testing import CliRunner

    from homdisc_cli.cli import app

    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["batch", str(specs), "-o", str(out), "--stages", "design",
                                 "--jobs", "1", "--no-progress"])
    assert r.exit_code == 2, r.output
    assert "3 case(s): 2 ok, 0 failed, 1 error" in r.output
    assert (out / "junit.xml").is_file()
    r = CliRunner().invoke(app, ["batch", str(specs / "a_good.yaml"), "-o", str(out),
                                 "--stages", "design", "-j", "1", "--no-progress"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(app, ["batch", str(specs), "-o", str(out), "--stages", "nope"])
    assert r.exit_code == 2 and "unknown stage" in r.output


def test_shipped_configs_design_stage(tmp_path: Path):
    """Every shipped config runs through the batch (design stage; all stages: below)."""
    out = tmp_path / "out"
    res = B.run_batch([ROOT / "configs"], out, stages="design", jobs=1, progress=False)
    bad = [(r["name"], r["error"]) for r in res["cases"] if r["status"] != "ok"]
    assert not bad
    assert len(_testcases(_junit(out))) == len(list((ROOT / "configs").glob("*.y*ml")))


@pytest.mark.slow
def test_shipped_configs_all_stages(tmp_path: Path):
    """The issue's acceptance run: `homdisc batch configs/ -o out/` (all stages)."""
    from typer.testing import CliRunner

    from homdisc_cli.cli import app

    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["batch", str(ROOT / "configs"), "-o", str(out),
                                 "--no-progress"])
    cases = _testcases(_junit(out))
    assert len(cases) == len(list((ROOT / "configs").glob("*.y*ml")))
    assert not any(c.find("error") is not None for c in cases), r.output
    # configs/tune_chain6.yaml is the showcase of `homdisc tune`: its default design does
    # not certify (its comment says so); every other shipped config does
    failed = sorted(c.get("name") for c in cases if c.find("failure") is not None)
    assert failed == ["tune-chain6"], r.output
    assert r.exit_code == 1


@pytest.mark.parametrize("fname, count", [("guide_mu_rho.yaml", 12),
                                          ("guide_h_noise.yaml", 9)])
def test_guide_sweeps_expand(fname, count):
    """The sweeps behind docs/guide.md expand to valid specs."""
    from homdisc_cli.spec.config import parse_spec

    cases = B.make_cases([ROOT / "configs" / "sweeps" / fname])
    assert len(cases) == count and all(c["error"] is None for c in cases)
    for c in cases:
        parse_spec(c["data"], source=c["source"])


def test_shipped_sweep_config_expands():
    cases = B.make_cases([ROOT / "configs" / "sweeps" / "chain3_mu_h.yaml"])
    names = [c["name"] for c in cases]
    assert len(names) == 6 and all(c["error"] is None for c in cases)
    assert names[0] == "chain3-sweep[mu=-0.5,h=0.05]"
    assert names[-1] == "chain3-sweep[mu=0.2,h=0.1]"
    assert cases[0]["dir"] == "chain3-sweep_mu=-0.5_h=0.05"
    from homdisc_cli.spec.config import parse_spec

    for c in cases:  # every expanded case is a valid spec
        parse_spec(c["data"], source=c["source"])


def test_stages_tune_and_export_are_accepted_and_opt_in():
    assert B.parse_stages(None) == ["design", "certify", "simulate"]
    assert B.parse_stages("export,design,tune") == ["design", "tune", "export"]
    with pytest.raises(SpecError, match="tune"):
        B.parse_stages("frob")


def test_export_stage_in_a_batch(tmp_path):
    res = B.run_batch([CONFIGS / "paper_remark_n2.yaml"], tmp_path / "o", jobs=1,
                      progress=False, stages="design,export")
    row = res["cases"][0]
    assert row["stages"]["export"]["status"] == "ok", row
    case_dir = tmp_path / "o" / row["dir"] / "export"
    assert any(p.suffix == ".c" for p in case_dir.iterdir())
    assert "export_verified" in (tmp_path / "o" / "summary.csv").read_text().splitlines()[0]


def test_a_certify_refusal_does_not_skip_simulate(tmp_path, write_spec):
    # A not nilpotent: certify refuses the plant, simulate still runs it
    p = write_spec(chain3(A=[[0, 1, 0], [0, 0, 1], [0, 0, 0.5]]), name="nonnil.yaml")
    res = B.run_batch([p], tmp_path / "o", jobs=1, progress=False)
    row = res["cases"][0]
    st = row["stages"]
    if st["certify"]["status"] != "error":
        pytest.skip("certify covers non-nilpotent plants now")
    assert st["simulate"]["status"] == "ok" and row["status"] == "error"
    assert row["error"].startswith("certify: ")


def test_a_sweep_over_h_computes_the_certificate_once(tmp_path):
    spec = chain3(h={"sweep": [0.05, 0.1]},
                  certify={"delta_points": 20, "sphere_points": 100, "k_max": 4})
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(spec))
    res = B.run_batch([p], tmp_path / "o", jobs=1, progress=False, stages="certify")
    reused = [r["certificate_reused"] for r in res["cases"]]
    assert reused == [False, True]
    c = [json.loads((tmp_path / "o" / r["dir"] / "certificate.json").read_text())
         for r in res["cases"]]
    assert c[0]["design_hash"] == c[1]["design_hash"]
    assert c[0]["kstar"]["per_k"] == c[1]["kstar"]["per_k"]  # h does not enter
    assert c[0]["at_h"]["h"] != c[1]["at_h"]["h"]  # only where x0 sits at h differs
