"""Issue 20 ("nothing lost, round 2"): hostile manifests, foreign files, crash-safe commit,
refused output folders, stable locks, batch collisions, limits and hostile inputs."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import REMARK_SMALL
from typer.testing import CliRunner

from homdisc_cli import batch as B
from homdisc_cli.cli import app
from homdisc_cli.errors import SpecError
from homdisc_cli.output.outdir import MANIFEST, OutputDir, OutputError, read_manifest

SPEC = REMARK_SMALL


def _tree(d: Path) -> list[str]:
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*"))


def _commit(path, files, command="design"):
    od = OutputDir(path, command=command)
    for k, v in files.items():
        od.text(k, v)
    return od.commit()


def _cli(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def _batch(paths, out, **kw):
    kw.setdefault("stages", "design")
    return B.run_batch([str(p) for p in paths], out, jobs=1, progress=False, **kw)


# -- item 1: a crafted manifest never reaches outside OUT ------------------------------


def test_crafted_manifest_cannot_delete_outside(tmp_path, monkeypatch):
    out = tmp_path / "o"
    _commit(out, {"gains.json": "1"})
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    absolute = tmp_path / "abs.txt"
    absolute.write_text("precious too")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "elsewhere" / "f").write_text("x")
    (out / "lnk").symlink_to(tmp_path / "elsewhere")
    (out / MANIFEST).write_text(json.dumps({"files": {"design": [
        "gains.json", "../victim.txt", str(absolute), "lnk/f", "./gains.json", "a/../../x"]}}))
    assert read_manifest(out) == {"design": ["gains.json", "lnk/f"]}
    monkeypatch.chdir(out)
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    r = _cli("design", spec, "-o", ".")
    assert r.exit_code == 0, r.output
    assert victim.read_text() == "precious"
    assert absolute.read_text() == "precious too"
    assert (tmp_path / "elsewhere" / "f").read_text() == "x"  # never through a symlink


# -- item 2: a file homdisc did not write is never replaced -----------------------------


def test_user_gains_json_without_manifest_is_refused(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "gains.json").write_text("user's")
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    r = _cli("design", spec, "-o", out)
    assert r.exit_code == 2
    assert "gains.json: exists and was not written by homdisc" in r.output
    assert (out / "gains.json").read_text() == "user's"
    assert _tree(out) == ["gains.json"]


def test_output_never_replaces_its_own_spec(tmp_path):
    sp = tmp_path / "sp"
    sp.mkdir()
    (sp / "gains.yaml").write_text(SPEC)
    r = _cli("design", sp / "gains.yaml", "-o", sp)
    assert r.exit_code == 2 and "would replace its own input" in r.output
    assert (sp / "gains.yaml").read_text() == SPEC
    assert _tree(sp) == ["gains.yaml"]
    # a design folder used as SPEC: reading it and writing into it (certify) still works,
    # re-designing it in place (frozen.yaml is the input) does not
    d = tmp_path / "d"
    assert _cli("design", sp / "gains.yaml", "-o", d).exit_code == 0
    frozen = (d / "frozen.yaml").read_text()
    r = _cli("certify", d, "-o", d)
    assert r.exit_code in (0, 1), r.output
    assert (d / "certificate.json").is_file()
    r = _cli("certify", d, "-o", tmp_path / "c")
    assert r.exit_code in (0, 1), r.output
    r = _cli("design", d, "-o", d)
    assert r.exit_code == 2 and "frozen.yaml" in r.output and "own input" in r.output
    assert (d / "frozen.yaml").read_text() == frozen


# -- item 3: batch never replaces a user's file or symlink by a case folder ------------


@pytest.mark.parametrize("kind", ["file", "symlink"])
def test_batch_refuses_user_entry_at_case_folder(tmp_path, kind):
    s = tmp_path / "s"
    s.mkdir()
    (s / "first.yaml").write_text("name: first\n" + SPEC)
    out = tmp_path / "bo"
    _batch([s], out)
    (s / "second.yaml").write_text("name: second\n" + SPEC)
    if kind == "file":
        (out / "second").write_text("user's")
    else:
        (tmp_path / "target").mkdir()
        (out / "second").symlink_to(tmp_path / "target")
    before = _tree(out)
    with pytest.raises(OutputError, match="second"):
        _batch([s], out)
    assert _tree(out) == before
    if kind == "file":
        assert (out / "second").read_text() == "user's"
    else:
        assert (out / "second").is_symlink() and os.listdir(tmp_path / "target") == []


# -- item 4: read-only OUT is found before anything changes ----------------------------


def test_unwritable_stage_leaves_everything_as_it_was(tmp_path, monkeypatch):
    out = tmp_path / "o"
    _commit(out, {"gains.json": "old"})
    (out / "notes.txt").write_text("mine")
    before = {p: (out / p).read_bytes() for p in _tree(out)}
    import homdisc_cli.output.outdir as O

    real_mkdir = os.mkdir

    def deny(p, *a, **k):
        if str(p).endswith(O.STAGE):
            raise PermissionError(13, "Permission denied", str(p))
        return real_mkdir(p, *a, **k)

    monkeypatch.setattr(O.os, "mkdir", deny)
    od = OutputDir(out, command="design")
    od.text("gains.json", "new")
    with pytest.raises(OutputError) as e:
        od.commit()
    assert ".homdisc" not in str(e.value) and "Permission denied" in str(e.value)
    assert {p: (out / p).read_bytes() for p in _tree(out)} == before
    assert os.listdir(tmp_path) == ["o"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_out_refused_at_once(tmp_path):
    out = tmp_path / "o"
    _commit(out, {"gains.json": "old"})
    os.chmod(out, 0o555)
    try:
        with pytest.raises(OutputError, match="not writable"):
            OutputDir(out, command="design")
    finally:
        os.chmod(out, 0o755)
    assert (out / "gains.json").read_text() == "old"


# -- item 5: kill -9 at any point of the commit ----------------------------------------

_KILLER = r"""
import os, shutil, signal, sys
n = int(sys.argv[2]); calls = [0]
def wrap(f):
    def g(*a, **k):
        calls[0] += 1
        if calls[0] == n:
            os.kill(os.getpid(), signal.SIGKILL)
        return f(*a, **k)
    return g
from homdisc_cli.output.outdir import OutputDir
for name in ("replace", "rename", "unlink", "rmdir", "mkdir", "fsync", "chmod"):
    setattr(os, name, wrap(getattr(os, name)))
od = OutputDir(sys.argv[1], command="simulate")
od.text("a.csv", "new a")
od.text("sub/c.csv", "new c")
od.commit()
print("done")
"""


def test_kill_9_anywhere_in_commit_is_recovered(tmp_path):
    old = {"a.csv": "old a", "b.csv": "old b"}
    new = {"a.csv": "new a", "sub/c.csv": "new c"}
    seen_partial = False
    for n in range(1, 60):
        root = tmp_path / f"r{n}"
        root.mkdir()
        out = root / "o"
        _commit(out, old, command="simulate")
        (out / "notes.txt").write_text("mine")
        r = subprocess.run([sys.executable, "-c", _KILLER, str(out), str(n)],
                           capture_output=True, text=True, check=False,
                           env={**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", "")})
        finished = r.returncode == 0
        OutputDir(out, command="design").close()  # the next run recovers
        files = {p: (out / p).read_text() for p in _tree(out) if (out / p).is_file()
                 and p != MANIFEST}
        files.pop("notes.txt")
        assert files in (old, new), (n, files)
        assert (out / "notes.txt").read_text() == "mine"
        assert sorted(os.listdir(root)) == ["o"]
        assert [e for e in os.listdir(out) if e.startswith(".")] == [MANIFEST]
        listed = read_manifest(out)["simulate"]
        assert sorted(listed) == sorted(files), n
        seen_partial |= not finished
        if finished:
            break
    assert seen_partial and finished


# -- items 6, 7: refused destinations; a directory in the way --------------------------


def test_filesystem_root_and_home_refused(tmp_path, monkeypatch):
    with pytest.raises(OutputError, match="filesystem root"):
        OutputDir("/", command="design")
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    with pytest.raises(OutputError, match="home directory"):
        OutputDir(home, command="design")
    assert os.listdir(home) == []


def test_directory_in_the_way_refused_before_anything(tmp_path, monkeypatch):
    out = tmp_path / "o"
    out.mkdir()
    (out / "gains.yaml").mkdir()
    monkeypatch.chdir(out)
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    r = _cli("design", spec, "-o", ".")
    assert r.exit_code == 2
    assert "gains.yaml: is a directory in the way" in r.output
    assert ".homdisc" not in r.output
    assert _tree(out) == ["gains.yaml"]


# -- item 8: the lock holds while OUT is being created ---------------------------------


def test_lock_stable_when_out_does_not_exist(tmp_path):
    out = tmp_path / "nx" / "a" / "b"
    first = OutputDir(out, command="batch")
    first.write_now("case/x.txt", "1")  # creates nx/a/b while the run works
    code = ("from homdisc_cli.output.outdir import OutputDir, OutputError\n"
            f"try:\n    OutputDir({str(out)!r})\nexcept OutputError as e:\n"
            "    print(e); raise SystemExit(2)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 2 and "another homdisc run" in r.stdout
    first.commit()
    assert (out / "case" / "x.txt").read_text() == "1"


# -- item 9: report names, a second Ctrl-C --------------------------------------------


def test_case_named_like_a_sweep_figure_keeps_off_it(tmp_path):
    s = tmp_path / "s"
    s.mkdir()
    (s / "a.yaml").write_text("name: sweep_mu.png\n" + SPEC)
    (s / "b.yaml").write_text("name: b\n" + SPEC.replace("mu: -1.0", "mu: {sweep: [-1, -0.5]}"))
    cases = B.make_cases([s], reserved=B.runner.REPORT_NAMES)
    assert all(not (c["dir"].startswith("sweep_") and c["dir"].endswith(".png"))
               for c in cases)
    out = tmp_path / "out"
    res = _batch([s], out)
    assert res["totals"]["cases"] == 3
    assert json.loads((out / "summary.json").read_text())["totals"]["cases"] == 3
    assert (out / "summary.json").is_file() and (out / "junit.xml").is_file()


def test_second_interrupt_while_writing_reports_keeps_them(tmp_path, monkeypatch):
    s = tmp_path / "s"
    s.mkdir()
    for n in ("a", "b"):
        (s / f"{n}.yaml").write_text(f"name: {n}\n" + SPEC)
    out = tmp_path / "out"
    real = B.runner.junit_xml

    def interrupted_again(*a, **k):
        os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, while reports are written
        return real(*a, **k)

    monkeypatch.setattr(B.runner, "junit_xml", interrupted_again)

    def stop(row):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _batch([s], out, on_case=stop)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"]["interrupted"] is True
    ET.parse(out / "junit.xml")


# -- item 15: a batch-wide case limit -------------------------------------------------


def test_batch_wide_case_limit(tmp_path):
    s = tmp_path / "s"
    s.mkdir()
    sweep = SPEC.replace("h: 0.05", "h: {sweep: {start: 0.01, stop: 0.1, num: 6000}}")
    for i in range(2):
        (s / f"c{i}.yaml").write_text(sweep)
    with pytest.raises(SpecError, match="more than 10000 cases"):
        _batch([s], tmp_path / "out")
    assert not (tmp_path / "out").exists()


# -- item 19: names ---------------------------------------------------------------------


def test_control_characters_and_huge_names_refused(tmp_path):
    import yaml

    from homdisc_cli.spec.config import parse_spec

    base = yaml.safe_load(SPEC)
    for bad, why in (("a\x1b[31mb", "control character"), ("x" * 100_000, "at most")):
        with pytest.raises(SpecError, match=why):
            parse_spec({**base, "name": bad})
    s = tmp_path / "s"
    s.mkdir()
    (s / "c.yaml").write_text(json.dumps({**base, "name": "bad\x07\x1bname"}))
    (s / "d.yaml").write_text(json.dumps({**base, "name": "y" * 100_000}))
    out = tmp_path / "out"
    res = _batch([s], out)
    assert {r["name"] for r in res["cases"]} == {"c", "d"}
    ET.parse(out / "junit.xml")
    assert max(len(line) for line in (out / "summary.md").read_text().splitlines()) < 2000


# -- item 20: scratch folders of stopped workers -------------------------------------


def test_interrupted_workers_leave_no_scratch_folders(tmp_path, monkeypatch):
    import tempfile

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    monkeypatch.setattr(tempfile, "tempdir", None)
    (scratch / "homdisc-batch-999999999-old").mkdir()  # of a batch killed with -9
    s = tmp_path / "s"
    s.mkdir()
    (s / "a.yaml").write_text("name: a\n" + SPEC)
    slow = SPEC.replace("certify: {delta_points: 8, sphere_points: 40, k_max: 3}",
                        "certify: {delta_points: 400, sphere_points: 40000, k_max: 10}")
    (s / "b.yaml").write_text("name: b\n" + slow)

    def stop(row):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        B.run_batch([str(s / "a.yaml"), str(s / "b.yaml")], tmp_path / "out",
                    stages="design,certify", jobs=2, progress=False, on_case=stop)
    assert [p.name for p in scratch.iterdir() if p.name.startswith("homdisc-batch-")] == []


# -- items 10, 18: --set values go through the file reader ----------------------------

_LEVELS = zip("abcdefgh", "bcdefghi", strict=True)
BOMB = "[" + ",".join(["&a [1,1,1,1,1,1,1,1,1]"]
                      + [f"&{c} [" + ",".join([f"*{p}"] * 9) + "]" for p, c in _LEVELS]) + "]"


@pytest.mark.parametrize("value", ["h=0x10", "h=1_000", "h=1:30", "h=017", "h=0b1",
                                   "design={objective: a, objective: b}",
                                   "name=" + "[" * 1200, f"name={BOMB}"])
def test_set_values_refused_like_file_values(tmp_path, value):
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    r = _cli("design", spec, "-o", tmp_path / "o", "--set", value)
    assert r.exit_code == 2, r.output
    assert not (tmp_path / "o").exists()


def test_set_alias_bomb_in_batch_is_an_error_case(tmp_path):
    s = tmp_path / "s"
    s.mkdir()
    (s / "a.yaml").write_text(SPEC)
    res = _batch([s], tmp_path / "out", overrides=[f"name={BOMB}"])
    assert res["cases"][0]["status"] == "error"
    assert "values" in res["cases"][0]["error"]


# -- item 13: --gains reads regular files only ----------------------------------------


def test_gains_fifo_and_device_refused(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for g in (fifo, Path("/dev/zero")):
        r = subprocess.run([sys.executable, "-m", "homdisc_cli.cli", "simulate", str(spec),
                            "--gains", str(g), "-o", str(tmp_path / "o"), "--no-progress"],
                           capture_output=True, text=True, timeout=60, check=False)
        assert r.returncode == 2 and "not a regular file" in r.stderr, r.stderr


# -- items 11, 12: budgets before work ------------------------------------------------


def test_tune_and_export_verify_refused_before_work(tmp_path):
    big = tmp_path / "big.yaml"
    big.write_text(SPEC.replace("certify: {delta_points: 8, sphere_points: 40, k_max: 3}",
                                "certify: {delta_points: 100000, sphere_points: 100000}"))
    r = _cli("tune", big, "-o", tmp_path / "t", "--no-progress")
    assert r.exit_code == 2 and "too large" in r.output
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    r = _cli("tune", spec, "-o", tmp_path / "t", "--no-progress", "--budget", "1e-6")
    assert r.exit_code == 2 and "cannot hold" in r.output
    r = _cli("export", spec, "-o", tmp_path / "e", "--verify", "--set",
             "simulation.t_final=1e7")
    assert r.exit_code == 2 and "too large" in r.output
    assert not (tmp_path / "t").exists() and not (tmp_path / "e").exists()


# -- item 16: closed standard output --------------------------------------------------


def test_closed_stdout_is_an_ordinary_exit(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    for args, code in (([str(spec), "-o", str(tmp_path / "o")], 0),
                       ([str(tmp_path / "missing.yaml")], 2)):
        r = subprocess.run([sys.executable, "-m", "homdisc_cli.cli", "design", *args],
                           stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           timeout=120, check=False, close_fds=True,
                           preexec_fn=lambda: os.close(1))
        assert r.returncode == code, r.stderr
        assert "Traceback" not in r.stderr


# -- item 17: no exit 3 from inputs that passed validation ----------------------------


@pytest.mark.parametrize("edits, cmd", [
    ([("h: 0.05", "h: !!float '0x10'")], "design"),
    ([("rho: 2.0", "rho: 1e-300")], "simulate"),
    ([("rho: 2.0", "rho: 5e-324")], "simulate"),
    ([("rho: 2.0", "rho: 1e-300"), ("mu: -1.0", "mu: -1e-100")], "simulate"),
    ([("certify:", "noise: {perturbation: {kind: uniform, amplitude: 1e308}}\ncertify:")],
     "simulate"),
    ([("mu: -1.0", "mu: -1.0000000000000002")], "design"),
])
def test_hostile_values_are_not_internal_errors(tmp_path, edits, cmd):
    text = SPEC
    for a, b in edits:
        text = text.replace(a, b)
    spec = tmp_path / "s.yaml"
    spec.write_text(text)
    r = _cli(cmd, spec, "-o", tmp_path / "o", "--no-progress")
    assert r.exit_code in (0, 1, 2), r.output
    assert "internal error" not in r.output


def test_output_symlink_loop_is_exit_2(tmp_path):
    loop = tmp_path / "loop"
    loop.symlink_to(loop)
    spec = tmp_path / "s.yaml"
    spec.write_text(SPEC)
    r = _cli("design", spec, "-o", loop)
    assert r.exit_code == 2 and "symbolic link" in r.output


# -- item 21: messages say the true reason --------------------------------------------

CHAIN3 = "A: [[0,1,0],[0,0,1],[0,0,0]]\nmu: -0.5\nrho: 1\nh: 0.1\n"


@pytest.mark.parametrize("b", ["1e300", "1e-300"])
def test_extreme_input_scale_is_named_as_scale(tmp_path, b):
    spec = tmp_path / "s.yaml"
    spec.write_text(CHAIN3 + f"B: [0, 0, {b}]\n")
    r = _cli("design", spec, "-o", tmp_path / "o")
    assert r.exit_code == 2
    assert "B: nonzero entries range" in r.output and "rank" not in r.output


@pytest.mark.parametrize("b", ["1e20", "1e-20", "1e-100"])
def test_design_is_invariant_under_input_scaling(b):
    """Equations (8) are invariant under B -> B/c, Y0 -> c Y0: the same dilation G_d, and
    the LMI (10) is solved to its accuracy (the SDP's optimum itself need not scale)."""
    import numpy as np

    from homdisc_cli.synthesis.design import design_controller

    A = np.diag([1.0, 1.0], 1)
    c = float(b)
    d1 = design_controller(A, np.array([[0.0], [0.0], [1.0]]), -0.5, 1.0)
    dc = design_controller(A, np.array([[0.0], [0.0], [c]]), -0.5, 1.0)
    np.testing.assert_allclose(dc.Gd, d1.Gd, rtol=1e-12, atol=1e-12)
    assert dc.lmi_residual < 1e-6
    assert np.all(np.isfinite(dc.K))


def test_mu_message_shows_the_value_given():
    import yaml

    from homdisc_cli.spec.config import parse_spec

    base = yaml.safe_load(SPEC)
    with pytest.raises(SpecError, match=r"got -1\.0000000000000002"):
        parse_spec({**base, "mu": -1.0000000000000002, "design": {}})


# -- item 14: the scheduler handshake has one deadline for the whole exchange ----------


@pytest.mark.parametrize("mode", ["eight-bytes-then-silence", "trickle"])
def test_scheduler_handshake_deadline_is_for_the_whole_exchange(mode):
    import socket
    import struct
    import threading

    from homdisc_cli.batch.executors import _probe_scheduler
    from homdisc_cli.errors import HomdiscError

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    port = srv.getsockname()[1]
    done = threading.Event()

    def serve():
        c, _ = srv.accept()
        data = struct.pack("<Q", 100) + b"x" * 100
        try:
            if mode == "trickle":  # each read returns in time, the whole never does
                for b in data:
                    if done.wait(0.3):
                        break
                    c.sendall(bytes([b]))
            else:
                c.sendall(data[:8])
                done.wait(10)
        except OSError:
            pass
        c.close()

    th = threading.Thread(target=serve, daemon=True)
    th.start()
    try:  # on main both were accepted (8 bytes read, each within its own timeout)
        with pytest.raises(HomdiscError, match="no complete Dask handshake within 1 s"):
            _probe_scheduler(f"tcp://127.0.0.1:{port}", 1.0)
    finally:
        done.set()
        th.join(2)
        srv.close()


def test_dask_batch_without_workers_ends_with_error_rows(tmp_path, monkeypatch):
    """Item 14: every worker gone (here: none at all) -- the batch does not hang; the
    waiting cases become errors and the reports are written."""
    distributed = pytest.importorskip("distributed")
    from homdisc_cli.batch import executors

    monkeypatch.setattr(executors, "NO_WORKER_GRACE_S", 1.0)
    s = tmp_path / "s"
    s.mkdir()
    (s / "a.yaml").write_text("name: a\n" + SPEC)
    with distributed.LocalCluster(processes=False, n_workers=0, dashboard_address=":0") as cl:
        out = tmp_path / "out"
        res = B.run_batch([str(s)], out, stages="design", scheduler=cl.scheduler_address,
                          progress=False)
    assert res.exit_code == 2
    assert "no Dask worker left" in res["cases"][0]["error"]
    ET.parse(out / "junit.xml")


def test_leftovers_of_the_old_directory_swap_are_recovered(tmp_path):
    """Item 5, for folders left by a homdisc that swapped whole directories: the
    previous contents hidden in `.OUT.homdisc-new-…` (after an exchange) give back the
    user's files; a missing OUT is restored from `.OUT.homdisc-old-…`."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "gains.json").write_text("new")
    (out / MANIFEST).write_text(json.dumps({"files": {"design": ["gains.json"]}}))
    hidden = tmp_path / ".o.homdisc-new-abc"
    hidden.mkdir()
    (hidden / "gains.json").write_text("old")
    (hidden / "notes.txt").write_text("mine")
    (hidden / MANIFEST).write_text(json.dumps({"files": {"design": ["gains.json"]}}))
    OutputDir(out, command="design").close()
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "gains.json").read_text() == "new"
    assert sorted(os.listdir(tmp_path)) == ["o"]

    out2 = tmp_path / "p"
    old = tmp_path / ".p.homdisc-old-xyz"
    old.mkdir()
    (old / "gains.json").write_text("previous")
    (old / MANIFEST).write_text(json.dumps({"files": {"design": ["gains.json"]}}))
    new = tmp_path / ".p.homdisc-new-uvw"
    new.mkdir()
    (new / "gains.json").write_text("unfinished")
    (new / "trajectory.csv").write_text("unfinished")  # no manifest: an unfinished stage
    OutputDir(out2, command="design").close()
    assert not (out2 / "trajectory.csv").exists()
    assert (out2 / "gains.json").read_text() == "previous"
    assert sorted(os.listdir(tmp_path)) == ["o", "p"]


def test_failure_after_the_commit_point_is_finished_by_the_next_run(tmp_path, monkeypatch):
    import homdisc_cli.output.outdir as O

    out = tmp_path / "o"
    _commit(out, {"a.csv": "old a", "b.csv": "old b"})
    real = os.replace
    calls = []

    def flaky(src, dst, *a, **k):
        calls.append(dst)
        if str(dst).endswith("b.csv"):
            raise OSError(5, "Input/output error", str(dst))
        return real(src, dst, *a, **k)

    monkeypatch.setattr(O.os, "replace", flaky)
    od = OutputDir(out, command="design")
    od.text("a.csv", "new a")
    od.text("b.csv", "new b")
    with pytest.raises(OutputError, match="b.csv: cannot write"):
        od.commit()
    monkeypatch.setattr(O.os, "replace", real)
    OutputDir(out, command="design").close()  # the next run finishes the commit
    assert (out / "a.csv").read_text() == "new a"
    assert (out / "b.csv").read_text() == "new b"
    assert sorted(os.listdir(out)) == [MANIFEST, "a.csv", "b.csv"]
    assert sorted(read_manifest(out)["design"]) == ["a.csv", "b.csv"]
