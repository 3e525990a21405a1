"""Every public function of the listed modules documents each of its parameters in a
numpydoc ``Parameters`` section (in the spirit of python-control's docstrings_test.py).

Add a module to ``MODULES`` once its public functions pass; the numeric modules are added
by whoever documents them.
"""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

MODULES = [
    "homdisc_cli.app.certify",
    "homdisc_cli.app.design",
    "homdisc_cli.app.simulate",
    "homdisc_cli.batch",
    "homdisc_cli.core.blockform",
    "homdisc_cli.certificate",
    "homdisc_cli.certificate.driver",
    "homdisc_cli.certificate.radii",
    "homdisc_cli.certificate.result",
    "homdisc_cli.cli",
    "homdisc_cli.spec.config",
    "homdisc_cli.core.control",
    "homdisc_cli.core.dilation",
    "homdisc_cli.errors",
    "homdisc_cli.core.flow",
    "homdisc_cli.core.linalg",
    "homdisc_cli.synthesis.multi",
    "homdisc_cli.simulation.noise",
    "homdisc_cli.output.outdir",
    "homdisc_cli.output.plotting",
    "homdisc_cli.registry",
    "homdisc_cli.app.runs",
    "homdisc_cli.schemes.sampling",
    "homdisc_cli.schemes.protocol",
    "homdisc_cli.simulation.simulate",
    "homdisc_cli.output.tables",
]

_SECTION = re.compile(r"-{3,}")


def documented_parameters(doc: str | None) -> set[str] | None:
    """Names in the ``Parameters`` / ``Other Parameters`` sections (None: no docstring).

    A numpydoc entry is a line at the section's indentation, ``name : type`` or
    ``a, b : type`` or ``**kwargs``.
    """
    if not doc:
        return None
    lines = inspect.cleandoc(doc).split("\n")
    names: set[str] = set()
    section = None
    for i, line in enumerate(lines):
        if i + 1 < len(lines) and _SECTION.fullmatch(lines[i + 1].strip()):
            section = line.strip()
            continue
        if _SECTION.fullmatch(line.strip()):
            continue
        if section in ("Parameters", "Other Parameters") and line and not line[0].isspace():
            for name in line.split(":")[0].split(","):
                names.add(name.strip().lstrip("*"))
    return names


def _public_functions(modname: str):
    mod = importlib.import_module(modname)
    names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
    for name in names:
        obj = getattr(mod, name, None)
        if not str(getattr(obj, "__module__", "")).startswith(modname):
            continue  # imported from elsewhere (checked there, or not ours)
        if inspect.isfunction(obj):
            yield name, obj
        elif inspect.isclass(obj):
            for attr, f in vars(obj).items():
                if attr.startswith("_"):
                    continue
                if isinstance(f, (staticmethod, classmethod)):
                    f = f.__func__
                if inspect.isfunction(f) and f.__qualname__.startswith(obj.__name__ + "."):
                    yield f"{name}.{attr}", f


def _cases():
    for modname in MODULES:
        for qualname, fn in _public_functions(modname):
            yield pytest.param(fn, id=f"{modname}.{qualname}")


def test_the_parser_sees_a_missing_parameter():
    def f(a, b, *args, **kwargs):
        """Summary.

        Parameters
        ----------
        a, b : int
            Two.
        *args
            More.
        """

    assert documented_parameters(f.__doc__) == {"a", "b", "args"}
    assert documented_parameters(None) is None


@pytest.mark.parametrize("fn", list(_cases()))
def test_public_parameters_are_documented(fn):
    params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
    if not params:
        return
    documented = documented_parameters(fn.__doc__)
    assert documented is not None, f"{fn.__qualname__}: no docstring"
    missing = [p for p in params if p not in documented]
    assert not missing, f"{fn.__qualname__}: parameters not documented: {missing}"
