"""The tutorial's quoted outputs are what homdisc prints (docs/regenerate.py)."""

from __future__ import annotations

import importlib.util
import sys

import pytest
from conftest import ROOT


def _tool():
    spec = importlib.util.spec_from_file_location("regenerate", ROOT / "docs" / "regenerate.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


R = _tool()


def test_every_tutorial_command_is_one_the_regenerator_runs():
    lines = R.TUTORIAL.read_text(encoding="utf-8").split("\n")
    cmds = R.commands(R.fenced_blocks(lines))
    texts = [c.text for c in cmds]
    assert "python" in texts and texts.count("echo $?") >= 4
    assert all(t in ("python", "echo $?") or t.startswith("homdisc ") for t in texts)
    # every quoted output line has words a real line can be matched by
    assert all(c.quoted or c.text.startswith("homdisc design motor") or c.text == "python"
               for c in cmds if c.text != "echo $?")


def test_matching_and_comparing_find_a_drifted_number():
    quoted = ["design: x", " alpha     6.04018", "…", " K   [-1253.11, 677.052]"]
    real = ["design: x", " K0  0", " alpha   6.04019", " beta 0.66", " K   [-1253.11, 677.052]"]
    assert R.match(quoted, real) == [0, 2, None, 4]
    c = R.Command(0, "homdisc design p.yaml", quoted, real)
    assert R.compare([c]) == []  # 6.04018 vs 6.04019: within the machine tolerance
    c.real = [*real[:2], " alpha   6.5", *real[3:]]
    bad = R.compare([c])
    assert len(bad) == 1 and "6.5" in bad[0]
    c.real = real[:1]  # a quoted line that is gone
    assert any("no line like" in b for b in R.compare([c]))
    # a line cut short with … matches the beginning of a longer line
    assert R.match(["warning: A is not … "], ["warning: A is not nilpotent at 3"]) == [0]
    # timings are never compared, rounding-level residuals agree with each other
    t = R.Command(0, "homdisc certify p.yaml", ["wrote out/ (1.58 s)", " r  2.9e-320"],
                  ["wrote out/ (9.99 s)", " r  1.1e-307"])
    assert R.compare([t]) == []
    e = R.Command(0, "echo $?", ["1"], ["0"])
    assert R.compare([e])


@pytest.mark.slow
def test_tutorial_outputs_agree_with_real_runs(tmp_path):
    """Runs every command of docs/tutorial.md (about 6 minutes: tune has a 240 s budget)
    and compares every quoted number with the real one."""
    cmds = R.run_all(tmp_path)
    bad = R.compare(cmds)
    assert not bad, "docs/tutorial.md drifted (run `make docs-outputs`):\n" + "\n".join(bad)
