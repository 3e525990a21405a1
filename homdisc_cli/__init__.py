"""homdisc: consistent discretization of finite/fixed-time homogeneous controllers.

The Python API, imported lazily so that ``import homdisc_cli`` (and ``homdisc --version``)
stay fast and do not pull in cvxpy::

    import homdisc_cli as hd
    spec = hd.load_spec("configs/paper_si_ft.yaml")   # or a design directory, or a dict
    d = hd.design(spec)                               # Design: Gd, K0, K, P, X, Y, ...
    c = hd.certify(spec)                              # CertifyResult: holds, certificate
    r = hd.simulate(spec, "explicit,consistent")      # scheme -> SimulationResult(t, x, u)
    r.plot(overlay=True)

``design``, ``certify`` and ``simulate`` at the package top are always these functions:
the modules of the same name (``homdisc_cli.design``, ...) are reached with
``from homdisc_cli.design import design_controller`` or ``importlib.import_module``,
never through the package attribute (see :class:`_Package`).
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

__version__ = "0.1.0"

# public name -> submodule that defines it
_EXPORTS: dict[str, str] = {
    "HomdiscError": "errors",
    "SpecError": "errors",
    "DesignError": "errors",
    "load_spec": "api",
    "design": "api",
    "certify": "api",
    "simulate": "api",
    "SimulationResult": "api",
    "Simulations": "api",
    "CertifyResult": "api",
    "parse_spec": "config",
    "spec_json_schema": "config",
    "Spec": "config",
    "Dilation": "dilation",
    "hnorm": "dilation",
    "design_controller": "design",
    "Design": "design",
    "continuous_control": "control",
    "Flow": "flow",
    "Sampler": "sampling",
    "make_scheme": "sampling",
    "SCHEMES": "sampling",
    "zoh": "sampling",
    "certify_design": "certify",
    "design_blocks": "multi",
    "make_multi_scheme": "multi",
    "run_design": "app_design",
    "run_simulate": "app_simulate",
    "run_certify": "app_certify",
    "tune_design": "tune",
    "TuneResult": "tune",
    "run_tune": "app_tune",
    "to_control": "interop",
    "MissingExtraError": "errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'homdisc_cli' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


#: public functions that share their name with a submodule
_SHADOWED = frozenset(k for k, v in _EXPORTS.items() if v == "api")


class _Package(types.ModuleType):
    """The package module: importing the submodule ``homdisc_cli.simulate`` must not
    replace the function ``homdisc_cli.simulate`` (Python's import system sets the
    package attribute to the submodule; that assignment is ignored for the API names)."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _SHADOWED and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
