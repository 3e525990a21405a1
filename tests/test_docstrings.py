"""Every public function and method of every module documents each of its parameters in a
numpydoc ``Parameters`` section (in the spirit of python-control's docstrings_test.py).

The docstrings are parsed by numpydoc's own parser (``numpydoc.docscrape``) and read with
``inspect.getdoc``, so a method that overrides a documented one inherits its docstring
and needs no copy. The modules are found by walking the package, not from a list.
"""

from __future__ import annotations

import importlib
import inspect
import pkgutil
import warnings

import pytest

import homdisc_cli

docscrape = pytest.importorskip("numpydoc.docscrape", reason="numpydoc (extra dev) not installed")

#: modules whose public functions do not all document their parameters yet (each entry is
#: a known gap: remove it once the module passes; the test fails if a listed module passes)
PENDING: set[str] = set()


def _module_names():
    for info in pkgutil.walk_packages(homdisc_cli.__path__, "homdisc_cli."):
        if not info.name.endswith("__main__") and not info.name.startswith("homdisc_cli.cli"):
            yield info.name


def documented_parameters(doc: str | None) -> set[str] | None:
    """Names in the ``Parameters`` / ``Other Parameters`` sections (None: no docstring)."""
    if not doc:
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # numpydoc warns on sections it does not know
        parsed = docscrape.NumpyDocString(doc)
    names: set[str] = set()
    for section in ("Parameters", "Other Parameters"):
        for p in parsed[section]:
            names.update(n.strip().lstrip("*") for n in p.name.split(","))
    return names


def _public_functions(modname: str):
    """(qualified name, function, the attribute as reached from the class) of every public
    function and method defined in ``modname`` (inherited methods are checked where they
    are defined)."""
    mod = importlib.import_module(modname)
    names = getattr(mod, "__all__", None) or [n for n in vars(mod) if not n.startswith("_")]
    for name in names:
        obj = getattr(mod, name, None)
        if getattr(obj, "__module__", None) != modname:
            continue  # imported from elsewhere (checked there, or not ours)
        if inspect.isfunction(obj):
            yield name, obj, obj
        elif inspect.isclass(obj):
            for attr, f in vars(obj).items():
                if attr.startswith(("_", "model_")):  # private, or pydantic's hooks
                    continue
                if isinstance(f, (staticmethod, classmethod)):
                    f = f.__func__
                if inspect.isfunction(f):
                    yield f"{name}.{attr}", f, getattr(obj, attr)


def _problems(modname: str) -> list[str]:
    out = []
    for qualname, fn, reached in _public_functions(modname):
        params = [p for p in inspect.signature(fn).parameters if p not in ("self", "cls")]
        if not params:
            continue
        documented = documented_parameters(inspect.getdoc(reached))
        if documented is None:
            out.append(f"{qualname}: no docstring")
            continue
        missing = [p for p in params if p not in documented]
        if missing:
            out.append(f"{qualname}: parameters not documented: {missing}")
    return out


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
    assert "kwargs" not in documented_parameters(inspect.getdoc(f))


class _Base:
    def batch(self, X):
        """Inputs.

        Parameters
        ----------
        X : array_like
            States.
        """


class _Child(_Base):
    def batch(self, X):  # no copy of the docstring
        return X


def test_an_override_inherits_the_documented_docstring():
    assert documented_parameters(inspect.getdoc(_Child.batch)) == {"X"}


def test_the_walk_finds_every_layer():
    names = set(_module_names())
    for layer in ("core", "synthesis", "schemes", "certificate", "simulation", "spec", "app"):
        assert any(n.startswith(f"homdisc_cli.{layer}.") for n in names), layer
    assert PENDING <= names  # no stale entry


@pytest.mark.parametrize("modname", sorted(_module_names()))
def test_public_parameters_are_documented(modname):
    problems = _problems(modname)
    if modname in PENDING:
        if not problems:
            pytest.fail(f"{modname} passes now: remove it from PENDING")
        pytest.xfail(f"{len(problems)} public function(s) not fully documented yet")
    assert not problems, "\n".join(problems)
