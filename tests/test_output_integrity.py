"""Output integrity (issue 14): build aside and swap in, manifest, lock, user files kept."""

from __future__ import annotations

import json
import os
import resource
import signal

import pytest

from homdisc_cli.output.outdir import MANIFEST, OutputDir, OutputError, read_manifest


def _tree(d):
    return sorted(p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file())


def _commit(path, files, command="simulate"):
    od = OutputDir(path, command=command)
    for k, v in files.items():
        od.text(k, v)
    return od.commit()


def test_rerun_removes_only_its_own_stale_files(tmp_path):
    out = tmp_path / "o"
    _commit(out, {"trajectory_explicit.csv": "1", "trajectory_consistent.csv": "2",
                  "comparison.png": "p"})
    _commit(out, {"gains.json": "g"}, command="design")
    (out / "notes.txt").write_text("mine")
    (out / "sub").mkdir()
    (out / "sub" / "keep.txt").write_text("mine too")
    _commit(out, {"trajectory_explicit.csv": "3", "comparison.pdf": "f"})
    assert _tree(out) == [MANIFEST, "comparison.pdf", "gains.json", "notes.txt",
                          "sub/keep.txt", "trajectory_explicit.csv"]
    assert (out / "trajectory_explicit.csv").read_text() == "3"
    assert read_manifest(out) == {"design": ["gains.json"],
                                  "simulate": ["comparison.pdf", "trajectory_explicit.csv"]}
    # no hidden staging / old / lock folders left beside it
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_user_file_at_an_output_name_is_never_overwritten(tmp_path):
    out = tmp_path / "o"
    _commit(out, {"summary.json": "1"})
    (out / "mine.csv").write_text("user")
    with pytest.raises(OutputError, match="not written by homdisc"):
        _commit(out, {"summary.json": "2", "mine.csv": "x"})
    assert (out / "mine.csv").read_text() == "user"
    assert (out / "summary.json").read_text() == "1"
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_directory_without_manifest_is_never_overwritten(tmp_path):
    """Issue 20 item 2: a folder without a manifest (the user's, or from homdisc 0.1): a
    same-named file is not homdisc's, so the commit is refused naming it."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text("old")
    (out / "other.txt").write_text("kept")
    with pytest.raises(OutputError, match="summary.json: exists and was not written"):
        _commit(out, {"summary.json": "new"})
    assert (out / "summary.json").read_text() == "old"
    assert (out / "other.txt").read_text() == "kept"
    assert sorted(os.listdir(out)) == ["other.txt", "summary.json"]


def test_failed_write_leaves_previous_results_untouched(tmp_path):
    """Disk full (simulated with RLIMIT_FSIZE: writes beyond it fail with EFBIG)."""
    out = tmp_path / "o"
    _commit(out, {"a.csv": "old a", "b.csv": "old b"})
    before = {p: (out / p).read_bytes() for p in _tree(out)}
    old_handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (10_000, hard))
    try:
        od = OutputDir(out, command="simulate")
        od.text("a.csv", "new a")
        od.text("big.csv", "x" * 50_000)
        with pytest.raises(OutputError, match="cannot write"):
            od.commit()
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old_handler)
    assert {p: (out / p).read_bytes() for p in _tree(out)} == before
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_nothing_written_when_not_committed(tmp_path):
    out = tmp_path / "x" / "o"
    od = OutputDir(out, command="design")
    od.write_now("case/a.txt", "staged")
    od.close()
    assert not (tmp_path / "x").exists() or os.listdir(tmp_path / "x") == []
    assert not out.exists()


def test_second_run_into_locked_directory_fails_clearly(tmp_path):
    out = tmp_path / "o"
    first = OutputDir(out, command="simulate")
    import subprocess
    import sys

    code = ("from homdisc_cli.output.outdir import OutputDir, OutputError\n"
            f"try:\n    OutputDir({str(out)!r})\nexcept OutputError as e:\n"
            "    print(e); raise SystemExit(2)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       check=False)
    assert r.returncode == 2, r.stderr
    assert "another homdisc run" in r.stdout
    first.text("a.txt", "1")
    first.commit()
    # released: the next run may write
    _commit(out, {"a.txt": "2"})
    assert (out / "a.txt").read_text() == "2"
    assert sorted(os.listdir(tmp_path)) == ["o"]


def test_lock_is_reentrant_within_a_process(tmp_path):
    a = OutputDir(tmp_path / "o", command="design")
    b = OutputDir(tmp_path / "o", command="certify")
    b.text("c.json", "{}")
    b.commit()
    a.text("g.json", "{}")
    a.commit()
    assert _tree(tmp_path / "o") == [MANIFEST, "c.json", "g.json"]


def test_output_in_working_directory_updates_in_place(tmp_path, monkeypatch):
    out = tmp_path / "o"
    _commit(out, {"t1.csv": "1", "t2.csv": "2"})
    (out / "mine").write_text("m")
    monkeypatch.chdir(out)
    _commit(".", {"t1.csv": "3"})
    assert _tree(out) == [MANIFEST, "mine", "t1.csv"]
    assert (out / "t1.csv").read_text() == "3"


def test_symlinked_output_directory_stays_a_symlink(tmp_path):
    real = tmp_path / "real"
    _commit(real, {"a": "1"})
    link = tmp_path / "link"
    link.symlink_to(real)
    _commit(link, {"b": "2"})
    assert link.is_symlink()
    assert _tree(real) == [MANIFEST, "b"]


def test_manifest_names_reserved(tmp_path):
    od = OutputDir(tmp_path / "o")
    with pytest.raises(OutputError, match="reserved"):
        od.text(MANIFEST, "x")
    od.close()


def test_cli_rerun_other_scheme_leaves_no_stale_trajectory(tmp_path):
    from typer.testing import CliRunner

    from homdisc_cli.cli import app

    spec = tmp_path / "s.yaml"
    spec.write_text(json.dumps({
        "A": [[0, 1], [0, 0]], "B": [[0], [1]], "mu": -0.5, "rho": 1.0, "h": 0.1,
        "simulation": {"x0": [1, 0], "t_final": 0.5}}))
    out = tmp_path / "o"
    r = CliRunner().invoke(app, ["simulate", str(spec), "-o", str(out), "-s", "explicit",
                                 "-s", "consistent"])
    assert r.exit_code == 0, r.output
    (out / "notes.md").write_text("user")
    r = CliRunner().invoke(app, ["simulate", str(spec), "-o", str(out), "-s", "explicit",
                                 "--format", "pdf"])
    assert r.exit_code == 0, r.output
    assert _tree(out) == [MANIFEST, "comparison.pdf", "notes.md", "summary.json",
                          "trajectory_explicit.csv"]
