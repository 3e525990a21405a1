"""The rules ARCHITECTURE.md states, checked on the code (not on a list kept by hand)."""

from __future__ import annotations

import ast
import pathlib

import pytest

PKG = pathlib.Path(__file__).resolve().parents[1] / "homdisc_cli"

#: the layers, lowest first; a module may import only its own layer and the ones below
RANK = {"errors": 0, "registry": 0, "core": 1, "synthesis": 2, "schemes": 3, "certificate": 4,
        "verified": 5, "simulation": 6, "tune": 7, "spec": 8, "output": 9, "app": 10,
        "export": 11, "batch": 12, "cli": 13}
#: what may sit at the top of the package
TOP = {"__init__.py", "__main__.py", "errors.py", "registry.py"}


def _modules():
    for p in sorted(PKG.rglob("*.py")):
        rel = p.relative_to(PKG.parent).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        yield p, ".".join(parts[:-1] if is_pkg else parts), is_pkg


def _imports(path, mod, is_pkg):
    """(line, absolute target) of every homdisc_cli import, top-level or inside functions."""
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - node.level + 1]
                tgt = ".".join(base + ([node.module] if node.module else []))
            else:
                tgt = node.module or ""
            if tgt.startswith("homdisc_cli"):
                yield node.lineno, tgt, [a.name for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("homdisc_cli"):
                    yield node.lineno, a.name, []


def test_top_level_holds_only_the_package_entry_points():
    top = {p.name for p in PKG.iterdir() if p.suffix == ".py"}
    assert top == TOP
    dirs = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert dirs == {k for k in RANK if k not in ("errors", "registry")}


def test_imports_point_down_only():
    bad = []
    for path, mod, is_pkg in _modules():
        parts = mod.split(".")
        if len(parts) < 2 or parts[1] == "__main__":
            continue
        src = parts[1]
        for line, tgt, names in _imports(path, mod, is_pkg):
            t = tgt.split(".")
            if len(t) == 1:  # the package root: its version, errors and registry
                if set(names) - {"__version__", "errors", "registry"}:
                    bad.append(f"{path.name}:{line} imports {names} from the package root")
                continue
            if RANK[t[1]] > RANK[src]:
                bad.append(f"{mod}:{line} ({src}) imports {tgt}")
    assert not bad, "\n".join(bad)


def test_the_numeric_core_imports_no_io_and_no_presentation():
    forbidden = ("matplotlib", "rich", "typer", "yaml", "pydantic")
    bad = []
    for path, mod, _ in _modules():
        if mod.split(".")[1:2] not in (["core"], ["synthesis"], ["schemes"], ["certificate"]):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                     else [])
            bad += [f"{mod}: {n}" for n in names if n.split(".")[0] in forbidden]
    assert not bad, bad


#: numbers that are overflow guards or floors wherever they appear
GUARDS = {600.0, 650.0, 700.0, 708.0, 709.0}


def _is_guard(v) -> bool:
    if not isinstance(v, float):  # the guards are floats (an int 600 is a count)
        return False
    v = abs(float(v))
    return v in GUARDS or (v != 0.0 and (v >= 1e100 or v <= 1e-100))


@pytest.mark.parametrize("layer", sorted(k for k in RANK if k not in ("errors", "registry")))
def test_no_overflow_guard_literal_outside_the_constants_module(layer):
    bad = []
    for path, mod, _ in _modules():
        if mod.split(".")[1:2] != [layer] or path.name == "constants.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and _is_guard(node.value):
                bad.append(f"{mod}:{node.lineno}: {node.value!r}")
    assert not bad, "\n".join(bad)


def _is_tolerance(v) -> bool:
    return isinstance(v, float) and 0.0 < abs(v) <= 1e-5


#: modules whose inline tolerances are not named yet
TOLERANCES_PENDING: set[str] = set()


@pytest.mark.parametrize("layer", sorted(k for k in RANK if k not in ("errors", "registry", "cli")))
def test_every_tolerance_is_a_named_constant(layer):
    """A small float (a tolerance, a slack, a floor) appears only as a module-level named
    constant (in core/constants.py or beside the one code that uses it), never inline in an
    expression or as a bare default value."""
    bad = []
    for path, mod, _ in _modules():
        if mod.split(".")[1:2] != [layer] or path.name == "constants.py":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        named = {id(sub) for node in tree.body if isinstance(node, (ast.Assign, ast.AnnAssign))
                 for sub in ast.walk(node)}
        bad += [f"{mod}:{node.lineno}: {node.value!r}" for node in ast.walk(tree)
                if isinstance(node, ast.Constant) and _is_tolerance(node.value)
                and id(node) not in named and mod not in TOLERANCES_PENDING]
    assert not bad, "\n".join(bad)


#: the test driver's template: its large numbers are counts and buffer sizes, not guards
C_TEMPLATE_COUNTS_ONLY = {"harness.c.tmpl"}


def test_no_guard_or_tolerance_literal_in_the_c_templates():
    """The generated controller's C takes its range guards and tolerances from the Python
    constants (through the exporter's substitutions), like the Python core: no number of
    magnitude ≥ 100 or in (0, 1e-5] is written in the code of a template (comments and
    strings aside)."""
    import re
    from importlib import resources

    root = resources.files("homdisc_cli.export") / "templates"
    bad = []
    names = sorted(p.name for p in root.iterdir() if p.name.endswith(".tmpl"))
    assert "wide_single.c.tmpl" in names
    for name in names:
        if name in C_TEMPLATE_COUNTS_ONLY:
            continue
        code = re.sub(r"/\*.*?\*/", "", (root / name).read_text(encoding="ascii"), flags=re.S)
        code = re.sub(r'"[^"\n]*"', '""', code)
        for m in re.finditer(r"(?<![\w.$])(\d+\.?\d*(?:[eE][-+]?\d+)?)[fFuUlL]?(?![\w.])", code):
            v = float(m.group(1))
            if v >= 100 or 0 < v <= 1e-5:
                bad.append(f"{name}: {m.group(0)}")
    assert not bad, "\n".join(bad)
