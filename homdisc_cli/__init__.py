"""homdisc: consistent discretization of finite/fixed-time homogeneous controllers.

Python API (docs/api.md), imported lazily so that ``import homdisc_cli`` (and
``homdisc --version``) stay fast and do not pull in cvxpy:

    from homdisc_cli import load_spec, design_controller, hnorm, make_scheme
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

# public name -> submodule that defines it
_EXPORTS: dict[str, str] = {
    "HomdiscError": "errors",
    "SpecError": "errors",
    "DesignError": "errors",
    "load_spec": "config",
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
    "simulate": "simulate",
    "certify_design": "certify",
    "design_blocks": "multi",
    "make_multi_scheme": "multi",
    "run_design": "app_design",
    "run_simulate": "app_simulate",
    "run_certify": "app_certify",
    "tune_design": "tune",
    "TuneResult": "tune",
    "run_tune": "app_tune",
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
