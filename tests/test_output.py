"""Atomic writers and the staged OutputDir (homdisc_cli/output.py)."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import yaml

from homdisc_cli.errors import HomdiscError
from homdisc_cli.output.outdir import (
    OutputDir,
    OutputError,
    atomic_path,
    csv_text,
    to_jsonable,
    write_csv,
    write_json,
    write_yaml,
)


def test_to_jsonable_numpy_and_nonfinite():
    obj = {
        "a": np.arange(3),
        "m": np.eye(2),
        "s": np.float64(1.5),
        "i": np.int64(3),
        "b": np.bool_(True),
        "nan": float("nan"),
        "inf": np.inf,
        "arr": np.array([1.0, np.nan, -np.inf]),
        "t": (1, 2),
        1: "int key",
    }
    out = to_jsonable(obj)
    assert out == {
        "a": [0, 1, 2],
        "m": [[1.0, 0.0], [0.0, 1.0]],
        "s": 1.5,
        "i": 3,
        "b": True,
        "nan": None,
        "inf": None,
        "arr": [1.0, None, None],
        "t": [1, 2],
        "1": "int key",
    }
    assert type(out["s"]) is float and type(out["i"]) is int and type(out["b"]) is bool


def test_to_jsonable_rejects_unknown():
    with pytest.raises(TypeError):
        to_jsonable(object())


def test_write_json_yaml_roundtrip(tmp_path):
    obj = {"K": np.array([[1.0, -2.5e-300, 3e300]]), "x": float("nan"), "ok": np.bool_(False)}
    p = write_json(tmp_path / "g.json", obj)
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"K": [[1.0, -2.5e-300, 3e300]], "x": None, "ok": False}
    q = write_yaml(tmp_path / "g.yaml", obj)
    assert yaml.safe_load(q.read_text()) == json.loads(text)


def test_write_json_exact_floats(tmp_path):
    x = np.random.default_rng(0).standard_normal(50)
    p = write_json(tmp_path / "x.json", {"x": x})
    assert json.loads(p.read_text())["x"] == x.tolist()


def test_write_csv(tmp_path):
    rows = np.array([[0.0, 1.0, 2.0], [0.1, np.pi, -1e-12]])
    p = write_csv(tmp_path / "t.csv", "t,x1,x2", rows)
    lines = p.read_text().splitlines()
    assert lines[0] == "t,x1,x2"
    back = np.loadtxt(p, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back, rows)
    assert csv_text(["a", "b"], np.zeros((0, 2))) == "a,b\n"
    with pytest.raises(ValueError):
        csv_text("a,b", np.zeros((2, 3)))


def test_atomic_path_failure_leaves_nothing(tmp_path):
    dest = tmp_path / "f.txt"
    dest.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(dest) as tmp:
        tmp.write_text("new")
        raise RuntimeError("boom")
    assert dest.read_text() == "old"
    assert os.listdir(tmp_path) == ["f.txt"]


def test_output_dir_stages_until_commit(tmp_path):
    out = tmp_path / "a" / "b"
    od = OutputDir(out)
    od.json("gains.json", {"x": np.ones(2)})
    od.csv("sub/t.csv", "t,x", [[0, 1]])
    od.text("note.txt", "hi\n")
    assert not out.exists()
    written = od.commit()
    assert [p.name for p in written] == ["gains.json", "t.csv", "note.txt"]
    assert json.loads((out / "gains.json").read_text()) == {"x": [1.0, 1.0]}
    assert (out / "sub" / "t.csv").read_text() == "t,x\n0,1\n"
    assert sorted(os.listdir(out)) == [".homdisc-manifest.json", "gains.json", "note.txt", "sub"]


def test_output_dir_bad_data_fails_before_disk(tmp_path):
    od = OutputDir(tmp_path / "o")
    with pytest.raises(TypeError):
        od.json("x.json", {"f": object()})
    assert not (tmp_path / "o").exists()


def test_output_dir_rejects_file_and_escaping_names(tmp_path):
    f = tmp_path / "file"
    f.write_text("")
    with pytest.raises(OutputError, match="not a directory"):
        OutputDir(f)
    od = OutputDir(tmp_path / "o")
    for bad in ("../x.json", "/abs.json", ""):
        with pytest.raises(OutputError):
            od.text(bad, "x")
    assert issubclass(OutputError, HomdiscError)


def test_output_dir_figure(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    od = OutputDir(tmp_path / "o")
    od.figure("p.png", fig)
    od.figure("p.pdf", fig)
    plt.close(fig)
    od.commit()
    assert (tmp_path / "o" / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (tmp_path / "o" / "p.pdf").read_bytes()[:4] == b"%PDF"


def test_written_files_are_world_readable_per_umask(tmp_path):
    """Atomic writes go through mkstemp (mode 0600); the final file follows the umask."""
    import os
    import stat

    from homdisc_cli.output.outdir import write_json

    mask = os.umask(0o022)
    os.umask(mask)
    p = tmp_path / "a.json"
    write_json(p, {"a": 1})
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask
