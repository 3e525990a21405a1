"""Batch integrity and faults (issue 14): user files kept, reserved report names, no
reading of its own outputs, reports on interrupt, --timeout, worker lifetime, --jobs cap,
Dask handshake deadline."""

from __future__ import annotations

import contextlib
import json
import socket
import threading
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from conftest import REMARK_SMALL

from homdisc_cli import batch as B
from homdisc_cli.batch.executors import _probe_scheduler, job_count
from homdisc_cli.errors import HomdiscError, SpecError

GOOD = REMARK_SMALL


def _specs(d: Path, names) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    for n in names:
        (d / f"{n}.yaml").write_text(f"name: {n}\n" + GOOD)
    return d


def _run(paths, out, **kw):
    kw.setdefault("stages", "design")
    return B.run_batch([str(p) for p in paths], out, jobs=1, progress=False, **kw)


def test_rerun_keeps_user_files_in_case_folders(tmp_path):
    specs = _specs(tmp_path / "s", ["one", "two"])
    out = tmp_path / "out"
    _run([specs], out)
    (out / "one" / "notes.txt").write_text("mine")
    (out / "one" / "sub").mkdir()
    (out / "one" / "sub" / "keep.txt").write_text("mine")
    (out / "README").write_text("mine")
    (specs / "two.yaml").unlink()
    res = _run([specs], out)
    assert res["totals"]["cases"] == 1
    assert (out / "one" / "notes.txt").read_text() == "mine"
    assert (out / "one" / "sub" / "keep.txt").read_text() == "mine"
    assert (out / "README").read_text() == "mine"
    assert (out / "one" / "case.json").is_file()
    # the case of the previous batch that no longer exists is gone (it was the batch's)
    assert not (out / "two").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "s"]


def test_case_names_cannot_clobber_reports(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    for i, n in enumerate(["junit.xml", "summary.json", "summary.csv", "summary.md"]):
        (d / f"c{i}.yaml").write_text(f"name: {n}\n" + GOOD)
    out = tmp_path / "out"
    res = _run([d], out)
    assert res.exit_code == 0
    ET.parse(out / "junit.xml")  # the report, not a case directory
    assert json.loads((out / "summary.json").read_text())["totals"]["cases"] == 4
    assert (out / "summary.csv").is_file() and (out / "summary.md").is_file()
    dirs = {r["dir"] for r in res["cases"]}
    assert dirs.isdisjoint(B.runner.REPORT_NAMES)


def test_never_reads_specs_inside_its_own_output(tmp_path):
    _specs(tmp_path / "tree", ["a"])
    out = tmp_path / "tree" / "out"
    pattern = str(tmp_path / "tree" / "**" / "*.yaml")
    counts = [_run([pattern], out)["totals"]["cases"] for _ in range(3)]
    assert counts == [1, 1, 1]
    # issue 20 item 9: `batch tree/out -o tree/out` has nothing to run: refused, and the
    # previous batch's case folders stay
    before = sorted(p.relative_to(out).as_posix() for p in out.rglob("*"))
    with pytest.raises(SpecError, match="no spec files to run"):
        _run([out / "a"], out)
    with pytest.raises(SpecError, match="no spec files to run"):
        _run([out], out)
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*")) == before


def test_interrupt_writes_final_reports_of_this_run(tmp_path):
    specs = _specs(tmp_path / "s", ["a", "b", "c"])
    out = tmp_path / "out"
    _run([specs], out)  # a previous, complete batch
    old = (out / "junit.xml").read_text()
    seen = []

    def stop_after_first(row):
        seen.append(row["name"])
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _run([specs], out, on_case=stop_after_first)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["totals"]["interrupted"] is True
    by = {r["name"]: r for r in summary["cases"]}
    assert by["a"]["status"] == "ok"
    assert by["b"]["status"] == "error" and "interrupted" in by["b"]["error"]
    assert (out / "junit.xml").read_text() != old
    tree = ET.parse(out / "junit.xml")
    assert len(tree.findall(".//error")) == 2
    assert not (out / "b").exists()  # nothing of the old run mixed in


def test_timed_case_stops_with_an_error_mentioning_the_timeout():
    import tempfile

    from homdisc_cli.batch.cases import make_cases
    from homdisc_cli.batch.worker import CaseOptions, run_case_timed

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "slow.yaml"
        p.write_text("name: slow\n" + GOOD.replace("t_final: 1.0", "t_final: 2000.0"))
        (case,) = make_cases([p])
    t0 = time.monotonic()
    row, files = run_case_timed(case, ["simulate"], CaseOptions(timeout=1.0))
    assert time.monotonic() - t0 < 30
    assert row["status"] == "error" and row["timed_out"]
    assert "--timeout 1 s" in row["error"]
    assert files == {}


@pytest.mark.slow
def test_timeout_per_case_is_an_error_mentioning_it(tmp_path):
    d = tmp_path / "s"
    d.mkdir()
    (d / "slow.yaml").write_text("name: slow\n" + GOOD.replace("t_final: 1.0", "t_final: 400.0"))
    (d / "zfast.yaml").write_text("name: zfast\n" + GOOD)
    out = tmp_path / "out"
    t0 = time.monotonic()
    res = _run([d], out, stages="design,simulate", timeout=1.5)
    assert time.monotonic() - t0 < 60
    by = {r["name"]: r for r in res["cases"]}
    assert by["slow"]["status"] == "error" and "--timeout 1.5 s" in by["slow"]["error"]
    assert by["zfast"]["status"] in ("ok", "error")  # the batch went on to the next case
    assert "zfast" in by
    junit = (out / "junit.xml").read_text()
    assert "timeout" in junit


def test_jobs_capped_by_cores_and_cases():
    import os

    assert job_count(1000, 12) <= min(os.cpu_count() or 1, 12)
    assert job_count(1000, 1) == 1
    assert job_count(None, 0) == 1


@contextlib.contextmanager
def _server(reply: bytes | None):
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)
    conns = []
    stop = threading.Event()

    def loop():
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            conns.append(c)
            if reply is not None:
                with contextlib.suppress(OSError):
                    c.recv(1024)
                    c.sendall(reply)

    th = threading.Thread(target=loop, daemon=True)
    th.start()
    try:
        yield srv.getsockname()[1]
    finally:
        stop.set()
        th.join(1)
        for c in conns:
            c.close()
        srv.close()


@pytest.mark.parametrize("reply", [None, b"HTTP/1.1 200 OK\r\n\r\nhello"])
def test_scheduler_handshake_has_a_deadline(reply):
    with _server(reply) as port:
        t0 = time.monotonic()
        with pytest.raises(HomdiscError, match="Dask"):
            _probe_scheduler(f"tcp://127.0.0.1:{port}", 1.0)
        assert time.monotonic() - t0 < 10


def test_scheduler_closed_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(HomdiscError, match="cannot connect"):
        _probe_scheduler(f"tcp://127.0.0.1:{port}", 1.0)


@pytest.mark.slow
def test_workers_die_with_a_killed_batch(tmp_path):
    """SIGKILL of the batch process: its worker processes exit too (PR_SET_PDEATHSIG /
    parent watch), instead of running on at 100 % CPU."""
    import os
    import signal
    import subprocess
    import sys

    d = tmp_path / "s"
    d.mkdir()
    for i in range(3):
        (d / f"s{i}.yaml").write_text(f"name: s{i}\n" + GOOD.replace("t_final: 1.0",
                                                                     "t_final: 2000.0"))
    p = subprocess.Popen([sys.executable, "-m", "homdisc_cli.cli", "batch", str(d), "-o",
                          str(tmp_path / "out"), "-j", "2", "--no-progress",
                          "--stages", "simulate"], start_new_session=True,
                         env={**os.environ, "PYTHONPATH": str(Path(__file__).parents[1])})

    def members():
        out = []
        for q in os.listdir("/proc"):
            if q.isdigit():
                try:
                    st = open(f"/proc/{q}/stat").read().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                if int(st[2]) == p.pid and st[0] not in "ZX" and int(q) != p.pid:
                    out.append(int(q))
        return out

    t0 = time.monotonic()
    while len(members()) < 2 and time.monotonic() - t0 < 60:
        time.sleep(0.2)
    assert len(members()) >= 2
    time.sleep(2)
    p.send_signal(signal.SIGKILL)
    p.wait()
    t0 = time.monotonic()
    while members() and time.monotonic() - t0 < 10:
        time.sleep(0.2)
    left = members()
    for q in left:
        with contextlib.suppress(ProcessLookupError):
            os.kill(q, signal.SIGKILL)
    assert not left
