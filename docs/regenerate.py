"""Regenerate the command outputs quoted in docs/tutorial.md from real runs (``make docs-outputs``).

The tutorial quotes what homdisc prints, shortened by hand (``…`` marks a cut). This script
runs every command of the tutorial in a scratch directory, in order, with the files the
text tells the reader to write, and replaces each quoted output line by the line of the
real output that has the same words (the line with every number replaced by ``#``); the
selection of lines and the ``…`` cuts stay as they are (a quoted line ending in `` …`` is
the beginning of a longer line). Lines it cannot match are listed
(the table's wrapping changed, or the text is gone): edit those by hand.

    python docs/regenerate.py            # rewrite docs/tutorial.md in place
    python docs/regenerate.py --check    # compare only; exit 1 on a difference

``tests/test_tutorial.py`` runs the same commands and compares the numbers of every quoted
line with the real ones (relative tolerance: the SDP's last digits differ between
machines), so a tutorial that drifts from what homdisc prints fails the slow test suite.
Timing figures are not compared, and the blocks of ``tune`` and ``certify --verified``
(their results depend on a wall-clock budget) are compared by their words only.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
TUTORIAL = ROOT / "docs" / "tutorial.md"

#: a number as homdisc prints it (also 1e−6 with a Unicode minus, 1.5e+06, -0.25)
NUMBER = re.compile(r"(?<![\w.])[-−]?\d+(?:\.\d+)?(?:e[-−+]?\d+)?(?![\w.])")
#: quoted lines whose numbers are wall-clock timings (not compared)
TIMING = re.compile(r"\d s\)|\bns\b|^tune: [\d.]+ s$|\(\d+(?:\.\d+)? s\)")
CUT = "…"


@dataclasses.dataclass
class Block:
    """A fenced block of the tutorial: its info string, body lines and line range."""

    info: str
    lines: list[str]
    start: int  # index of the line after the opening fence
    end: int  # index of the closing fence


@dataclasses.dataclass
class Command:
    """One ``$ ...`` line of a console block with its quoted and its real output."""

    block: int
    text: str
    quoted: list[str]
    real: list[str] = dataclasses.field(default_factory=list)
    exit_code: int | None = None
    loose: bool = False
    skipped: bool = False


def fenced_blocks(lines: list[str]) -> list[Block]:
    out, i = [], 0
    while i < len(lines):
        if lines[i].startswith("```"):
            info = lines[i][3:].strip()
            j = i + 1
            while not lines[j].startswith("```"):
                j += 1
            out.append(Block(info, lines[i + 1:j], i + 1, j))
            i = j + 1
        else:
            i += 1
    return out


def commands(blocks: list[Block]) -> list[Command]:
    """The commands of the console blocks (``$ echo $?`` is kept as a command: its quoted
    output is the previous command's exit code); a console block right after the Python
    block is that snippet's output (command ``python``)."""
    out: list[Command] = []
    for bi, b in enumerate(blocks):
        if b.info:
            continue
        if bi and blocks[bi - 1].info == "python" and not any(x.startswith("$ ") for x in b.lines):
            out.append(Command(bi, "python", list(b.lines)))
            continue
        cur = None
        for line in b.lines:
            if line.startswith("$ "):
                cur = Command(bi, line[2:], [])
                out.append(cur)
            elif cur is not None:
                cur.quoted.append(line)
    return out


def yaml_blocks(blocks: list[Block]) -> list[str]:
    return ["\n".join(b.lines) + "\n" for b in blocks if b.info == "yaml"]


def python_block(blocks: list[Block]) -> str:
    return "\n".join(next(b.lines for b in blocks if b.info == "python")) + "\n"


# ------------------------------------------------------------------ the tutorial's steps
def _edit(path: Path, **changes) -> None:
    data = yaml.safe_load(path.read_text())
    for k, v in changes.items():
        data[k] = v
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def prepare(cmd: Command, index: int, work: Path, ys: list[str], done: set[str]) -> None:
    """Write the files the tutorial's text asks for before command ``cmd`` (the text
    around each block says it; this is that text as code, checked by the slow test)."""
    plant = work / "plant.yaml"
    if not plant.exists():
        plant.write_text(ys[0])  # section 1: "Save this as plant.yaml"
    if cmd.text.startswith("homdisc certify plant.yaml -o out/") and "certify1" in done \
            and "mu05" not in done:
        _edit(plant, mu=-0.5)  # section 4: "Set mu: -0.5 in plant.yaml"
        done.add("mu05")
    if cmd.text.startswith("homdisc certify plant.yaml -o out/"):
        done.add("certify1")
    if "plant_mu1.yaml" in cmd.text and not (work / "plant_mu1.yaml").exists():
        data = yaml.safe_load(plant.read_text())
        data["mu"] = -1.0
        data.update(yaml.safe_load(ys[1]))  # the tune: section
        (work / "plant_mu1.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    if "noisy.yaml" in cmd.text and not (work / "noisy.yaml").exists():
        data = yaml.safe_load(plant.read_text())
        data["name"] = "my-plant-noisy"
        data["simulation"]["schemes"] = ["explicit", "consistent"]
        data.update(yaml.safe_load(ys[2]))  # the noise: section
        (work / "noisy.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    if "motor.yaml" in cmd.text and not (work / "motor.yaml").exists():
        data = yaml.safe_load((ROOT / "configs" / "dc_motor_ft.yaml").read_text())
        data["name"] = "motor"
        (work / "motor.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


#: commands whose result depends on a wall-clock budget: compared by their words only
LOOSE = ("homdisc tune", "--verified")


def run_all(work: Path, lines: list[str] | None = None, log=None,
            skip: tuple[str, ...] = ()) -> list[Command]:
    """Run every command of the tutorial in ``work``; fill ``real`` and ``exit_code``.
    Commands containing one of ``skip`` are not run (and not compared)."""
    lines = TUTORIAL.read_text(encoding="utf-8").split("\n") if lines is None else lines
    blocks = fenced_blocks(lines)
    cmds = commands(blocks)
    ys = yaml_blocks(blocks)
    env = dict(os.environ, COLUMNS="80", NO_COLOR="1", TERM="dumb")
    env.pop("FORCE_COLOR", None)
    done: set[str] = set()
    last = None
    for i, c in enumerate(cmds):
        c.loose = any(k in c.text for k in LOOSE)
        if c.text == "echo $?":
            c.skipped = last is None
            c.real = c.quoted if c.skipped else [str(last)]
            continue
        if any(k in c.text for k in skip):
            c.skipped, c.real, last = True, list(c.quoted), None
            continue
        prepare(c, i, work, ys, done)
        if c.text == "python":
            argv = [sys.executable, "-c", python_block(blocks)]
        else:
            if not c.text.startswith("homdisc "):
                raise ValueError(f"the tutorial runs a command this script does not know: {c.text}")
            argv = [sys.executable, "-m", "homdisc_cli", *c.text.split()[1:]]
        if log:
            log(f"$ {c.text}")
        p = subprocess.run(argv, cwd=work, env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, timeout=900)
        c.real = p.stdout.rstrip("\n").split("\n")
        c.exit_code = last = p.returncode
    return cmds


# ------------------------------------------------------------------ matching and comparing
def skeleton(line: str) -> str:
    """The words of a line: numbers replaced by #, runs of spaces collapsed."""
    return " ".join(NUMBER.sub("#", line).split())


def numbers(line: str) -> list[float]:
    return [float(x.replace("−", "-")) for x in NUMBER.findall(line)]


def match(quoted: list[str], real: list[str]) -> list[int | None]:
    """For every quoted line the index of the real line with its skeleton, in order
    (None for a cut ``…`` or a line with no match)."""
    out: list[int | None] = []
    pos = 0
    sk = [skeleton(r) for r in real]
    for q in quoted:
        if q.strip() == CUT:
            out.append(None)
            continue
        s = skeleton(q)
        if s.endswith(" " + CUT):  # a line cut short: its beginning must match
            s = s[: -len(CUT) - 1]
            same = [k for k in range(len(real)) if sk[k].startswith(s)]
        else:
            same = [k for k in range(len(real)) if sk[k] == s]
        # in order; out of order only if a table reflowed
        j = next((k for k in same if k >= pos), same[0] if same else None)
        out.append(j)
        if j is not None:
            pos = j + 1
    return out


def close(a: float, b: float, rtol: float) -> bool:
    if a == b:
        return True
    if max(abs(a), abs(b)) < 1e-9:  # rounding-level residuals: any such pair agrees
        return True
    return math.isclose(a, b, rel_tol=rtol)


def compare(cmds: list[Command], rtol: float = 2e-3) -> list[str]:
    """Every disagreement between the quoted and the real outputs, one line each."""
    bad = []
    for c in cmds:
        if c.skipped:
            continue
        if c.text == "echo $?":
            if c.quoted != c.real:
                bad.append(f"exit code: tutorial says {c.quoted}, the command exited {c.real}")
            continue
        for q, j in zip(c.quoted, match(c.quoted, c.real), strict=True):
            if q.strip() == CUT:
                continue
            if j is None:
                bad.append(f"{c.text}: no line like {q.strip()!r} in the real output")
                continue
            if c.loose or TIMING.search(q):
                continue
            a, b = numbers(q), numbers(c.real[j])
            if q.rstrip().endswith(CUT):
                b = b[: len(a)]
            if len(a) != len(b) or not all(close(x, y, rtol) for x, y in zip(a, b, strict=True)):
                bad.append(f"{c.text}: tutorial {q.strip()!r} vs real {c.real[j].strip()!r}")
    return bad


def regenerate(lines: list[str], cmds: list[Command]) -> tuple[list[str], list[str]]:
    """The tutorial with every matched quoted line replaced by its real line, and the quoted
    lines that matched nothing (kept as they are)."""
    out = list(lines)
    blocks = fenced_blocks(lines)
    unmatched = []
    by_block: dict[int, list[Command]] = {}
    for c in cmds:
        by_block.setdefault(c.block, []).append(c)
    for bi in sorted(by_block, reverse=True):  # from the end: earlier indices stay valid
        b = blocks[bi]
        new: list[str] = []
        for c in by_block[bi]:
            if c.text != "python":
                new.append(f"$ {c.text}")
            if c.text == "echo $?" or c.skipped:
                new += c.real if not c.skipped else c.quoted
                continue
            for q, j in zip(c.quoted, match(c.quoted, c.real), strict=True):
                if j is None and q.strip() != CUT:
                    unmatched.append(f"{c.text}: {q.strip()}")
                keep = j is None or q.rstrip().endswith(CUT)  # a cut line stays as written
                new.append(q if keep else c.real[j].rstrip())
        out[b.start:b.end] = new
    return out, unmatched


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="compare only; exit 1 on a difference")
    ap.add_argument("--skip", action="append", default=[], metavar="TEXT",
                    help="do not run the commands containing TEXT (e.g. --skip tune)")
    args = ap.parse_args(argv)
    lines = TUTORIAL.read_text(encoding="utf-8").split("\n")
    work = Path(tempfile.mkdtemp(prefix="homdisc-tutorial-"))
    try:
        cmds = run_all(work, lines, log=lambda m: print(m, file=sys.stderr, flush=True),
                       skip=tuple(args.skip))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    bad = compare(cmds)
    if args.check:
        print("\n".join(bad) or "the tutorial's outputs agree with the real ones")
        return 1 if bad else 0
    new, unmatched = regenerate(lines, cmds)
    TUTORIAL.write_text("\n".join(new), encoding="utf-8")
    for u in unmatched:
        print(f"not matched (edit by hand): {u}", file=sys.stderr)
    print(f"rewrote {TUTORIAL.relative_to(ROOT)}; {len(unmatched)} line(s) not matched")
    return 0


if __name__ == "__main__":
    sys.exit(main())
