"""docs/ describes what the code has: every spec field is in docs/spec.md, every key of
gains.json, certificate.json and summary.json is in docs/outputs.md.

A name counts as documented when it appears inside a backtick span of the page (as
`name`, `parent.name`, `name[]`, ...). Adding a spec field or an output key without
documenting it fails here.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CONFIGS = ROOT / "configs"


def _backtick_names(page: str) -> set[str]:
    text = (DOCS / page).read_text(encoding="utf-8")
    names: set[str] = set()
    for span in re.findall(r"`([^`\n]+)`", text):
        names.update(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", span))
    return names


def _model_fields(model, seen=None):
    """(model name, field name) of a pydantic model and of the models nested in it."""
    from pydantic import BaseModel

    seen = set() if seen is None else seen
    if model in seen:
        return
    seen.add(model)
    for name, info in model.model_fields.items():
        yield model.__name__, info.alias or name
        for sub in _nested_models(info.annotation):
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                yield from _model_fields(sub, seen)


def _nested_models(tp):
    import typing

    args = typing.get_args(tp)
    if not args:
        return [tp]
    out = []
    for a in args:
        out.extend(_nested_models(a))
    return out


def test_every_spec_field_is_in_spec_md():
    from homdisc_cli.spec.models import Spec

    names = _backtick_names("spec.md")
    fields = list(_model_fields(Spec))
    assert len(fields) > 25  # the walk reaches the nested sections
    missing = sorted({f"{m}.{f}" for m, f in fields if f not in names})
    assert not missing, f"docs/spec.md does not mention: {missing}"


def _keys(obj, prefix=""):
    """Every key of a JSON-like tree, with its dotted path (lists: their first element)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield f"{prefix}{k}", k
            yield from _keys(v, f"{prefix}{k}.")
    elif isinstance(obj, list) and obj and isinstance(obj[0], dict):
        yield from _keys(obj[0], prefix.rstrip(".") + "[].")


def _undocumented(tree, names, skip=()):
    return sorted(path for path, key in _keys(tree)
                  if key not in names and not path.startswith(tuple(skip)))


#: subtrees that hold data, not named outputs (the spec echoed, option dicts, matrices)
_DATA = ("noise.perturbation.", "noise.measurement.", "options.", "transform.")


@pytest.fixture(scope="module")
def single_spec():
    from homdisc_cli import load_spec

    return load_spec(CONFIGS / "paper_remark_n2.yaml")


@pytest.fixture(scope="module")
def multi_spec():
    from homdisc_cli import load_spec

    return load_spec(CONFIGS / "paper_cascade.yaml")


@pytest.fixture(scope="module")
def general_spec():
    from homdisc_cli import load_spec

    return load_spec(CONFIGS / "dc_motor_ft.yaml")


def test_gains_keys_are_in_outputs_md(single_spec, multi_spec, general_spec):
    from homdisc_cli.app.design import run_design

    names = _backtick_names("outputs.md")
    for spec in (single_spec, multi_spec, general_spec):
        gains, code = run_design(spec, None)
        assert code == 0
        missing = _undocumented(gains, names, _DATA)
        assert not missing, f"{spec.name}: gains.json keys missing in docs/outputs.md: {missing}"


def test_certificate_keys_are_in_outputs_md(single_spec, multi_spec, general_spec):
    from homdisc_cli.app.certify import run_certify

    names = _backtick_names("outputs.md")
    for spec in (single_spec, multi_spec, general_spec):
        cert, _code = run_certify(spec, None, delta_points=6, sphere_points=8, k_max=2,
                                  progress=False)
        cert.pop("wall_time_s", None)  # printed by the CLI, not a key of the file
        missing = _undocumented(cert, names, _DATA)
        assert not missing, f"{spec.name}: certificate.json keys missing: {missing}"


def test_summary_keys_are_in_outputs_md(single_spec, multi_spec):
    from homdisc_cli.app.simulate import run_simulate

    names = _backtick_names("outputs.md")
    for spec in (single_spec, multi_spec):
        summary, code = run_simulate(spec, None, schemes=["consistent"], t_final=0.5)
        assert code == 0
        metrics = summary.pop("schemes")["consistent"]  # keyed by scheme name
        missing = _undocumented(summary, names, _DATA)
        missing += ["schemes.<scheme>." + m for m in _undocumented(metrics, names)]
        assert not missing, f"{spec.name}: summary.json keys missing: {missing}"


def test_every_command_is_in_readme():
    """`homdisc COMMAND` of every registered command appears in README.md."""
    import typer

    from homdisc_cli.cli import app

    commands = sorted(typer.main.get_command(app).commands)
    assert {"design", "certify", "simulate"} <= set(commands)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    missing = [c for c in commands if f"homdisc {c}" not in readme]
    assert not missing, f"README.md does not show: {missing}"


def test_the_paper_configs_carry_the_papers_printed_solutions():
    """configs/paper_si_*.yaml give X, Y exactly as printed in the paper (conftest's copy)."""
    import yaml
    from conftest import CONFIGS, X_FT, X_FXT, Y_FT, Y_FXT

    for name, (X, Y) in {"paper_si_ft": (X_FT, Y_FT), "paper_si_fxt": (X_FXT, Y_FXT)}.items():
        data = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
        assert data["design"]["X"] == X and data["design"]["Y"] == Y, name
