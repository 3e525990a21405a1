"""User-facing text never cites the paper's LaTeX labels or the developers' SPEC sections.

Users have the printed paper, not its .tex source (labels such as ``eq:LMI`` or
``thm:consistency``) nor SPEC.md. They read README.md, docs/*.md, the shipped configs,
``--help`` of every command, messages, plot titles, certificate verdicts and docstrings.
This test walks all of them: the Markdown and YAML files as text, every string literal of
the package (an ``ast`` walk over str constants: docstrings, messages, titles, help texts;
developer ``#`` comments are not string literals and may keep labels), and the rendered
``--help`` of every typer command. Name things in words plus the paper's printed numbers
("equation (10)", "Theorem 5").
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "homdisc_cli"

#: a LaTeX label of the paper (eq:LMI, thm:consistency, fig:W, rem:Gd_diag, ...) or a
#: section of the developers' SPEC.md
LABEL = re.compile(r"\b(?:eq|thm|lem|cor|rem|fig|sec|prop|def|as):[A-Za-z0-9_(]|SPEC\s*§")


def labels_in(text: str) -> list[str]:
    """The offending snippets of ``text`` (empty when it is clean)."""
    return [text[max(0, m.start() - 30): m.end() + 20].replace("\n", " ")
            for m in LABEL.finditer(text)]


def _rel(p: Path) -> str:
    return str(p.relative_to(ROOT))


def test_pattern_catches_labels_and_spares_words():
    bad = ["Theorem thm:consistency holds", "see eq:hom_consist_reduced", "(SPEC §12)",
           "Fig. fig:W", "Lemma lem:hom_z", "Remark rem:feas", "cor:cascade",
           "eq:R(phi)", "Assumption as:1", "SPEC§9", "Definition def:cons_discr_control"]
    good = ["Theorem 5 holds", "equation (10)", "frequency: 2.0", "Fig. 1", "spec: a.yaml",
            "freq: 1", "codec: x", "Lemma 2, item 1", "decor: 1", "kind: uniform"]
    assert all(labels_in(s) for s in bad), [s for s in bad if not labels_in(s)]
    assert not any(labels_in(s) for s in good), [s for s in good if labels_in(s)]


def _text_files() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    files += sorted((ROOT / "configs").rglob("*.yaml"))
    return [f for f in files if f.is_file()]


@pytest.mark.parametrize("path", _text_files(), ids=_rel)
def test_docs_and_configs_have_no_labels(path):
    hits = labels_in(path.read_text(encoding="utf-8"))
    assert not hits, f"{_rel(path)}: {hits}"


def _string_literals(path: Path):
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            yield node.lineno, node.value


def test_package_strings_have_no_labels():
    """Every string literal of homdisc_cli: docstrings, messages, plot titles, help texts."""
    assert (PACKAGE / "__init__.py").is_file()
    offenders = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for line, s in _string_literals(path):
            offenders += [f"{_rel(path)}:{line}: {h}" for h in labels_in(s)]
    assert not offenders, "\n".join(offenders)


def _command_paths(cmd, prefix: tuple[str, ...] = ()):
    yield prefix
    subs = getattr(cmd, "commands", None) or {}  # a group (typer may vendor click)
    for name, sub in sorted(subs.items()):
        yield from _command_paths(sub, prefix + (name,))


def test_help_texts_have_no_labels():
    """The rendered ``--help`` of the program and of every (sub)command."""
    from homdisc_cli.cli import app

    group = typer.main.get_command(app)
    paths = list(_command_paths(group))
    assert len(paths) >= 5  # the program and its commands (design, certify, simulate, ...)
    runner = CliRunner()
    offenders = []
    for path in paths:
        r = runner.invoke(app, [*path, "--help"], terminal_width=200)
        assert r.exit_code == 0, (path, r.output)
        offenders += [f"homdisc {' '.join(path)} --help: {h}" for h in labels_in(r.output)]
    assert not offenders, "\n".join(offenders)
