"""homdisc: consistent discretization of finite/fixed-time homogeneous controllers.

The Python API, imported lazily so that ``import homdisc_cli`` (and ``homdisc --version``)
stay fast and do not pull in cvxpy::

    import homdisc_cli as hd
    spec = hd.load_spec("configs/paper_si_ft.yaml")   # or a design directory, or a dict
    d = hd.design(spec)                               # Design: Gd, K0, K, P, X, Y, ...
    c = hd.certify(spec)                              # CertifyResult: holds, certificate
    r = hd.simulate(spec, "explicit,consistent")      # scheme -> SimulationResult(t, x, u)
    r.plot(overlay=True)

The layers are subpackages, each importing only the ones below it (ARCHITECTURE.md):
``core`` (dilation, flow, control, sampled matrices), ``synthesis`` (the design),
``schemes``, ``certificate``, ``verified``, ``simulation``, ``tune``, ``spec`` (the YAML
spec), ``output``, ``app`` (the stages behind the commands and this API), ``export``,
``batch`` and ``cli``. The names below are the stable import paths.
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
    "load_spec": "app.api",
    "design": "app.api",
    "certify": "app.api",
    "simulate": "app.api",
    "SimulationResult": "app.api",
    "Simulations": "app.api",
    "CertifyResult": "app.api",
    "parse_spec": "spec.config",
    "spec_json_schema": "spec.config",
    "Spec": "spec.models",
    "Dilation": "core.dilation",
    "hnorm": "core.dilation",
    "design_controller": "synthesis.design",
    "Design": "synthesis.design",
    "continuous_control": "core.control",
    "Flow": "core.flow",
    "Sampler": "schemes.sampling",
    "make_scheme": "schemes.sampling",
    "SCHEMES": "schemes.sampling",
    "zoh": "core.sampled",
    "certify_design": "certificate",
    "design_blocks": "synthesis.multi",
    "make_multi_scheme": "schemes.multi",
    "run_design": "app.design",
    "run_simulate": "app.simulate",
    "run_certify": "app.certify",
    "tune_design": "tune.search",
    "TuneResult": "tune.search",
    "run_tune": "app.tune",
    "to_control": "app.interop",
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

