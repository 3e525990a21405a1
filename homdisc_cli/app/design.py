"""The ``design`` command's logic, callable without the CLI (used by ``cli.design`` and
``homdisc batch``).

:func:`run_design` designs the controller of a loaded spec (Theorem 3; per
block for a multi-input spec) and writes ``gains.json``, ``gains.yaml`` (docs/outputs.md)
and ``frozen.yaml`` (the spec with the designed X, Y filled in) into ``out_dir`` only after
the computation succeeded.
"""

from __future__ import annotations

import time
from collections import OrderedDict
from pathlib import Path
from typing import Any

from ..output.outdir import OutputDir, spec_inputs, yaml_text
from ..output.provenance import content_hash, run_metadata
from ..spec.config import FROZEN_SPEC
from ..spec.frozen import frozen_spec_data
from .runs import DesignRun

#: the command name under which the outputs are listed in the manifest
COMMAND = "design"

def frozen_text(spec: Any, gains: dict[str, Any]) -> str:
    """frozen.yaml: the spec with the designed X, Y, and a comment saying where from."""
    head = (f"# frozen design written by homdisc {gains.get('homdisc_version')} from "
            f"{spec.source} (sha256 {spec.sha256})\n"
            "# give this directory (or this file) to certify / simulate instead of the spec\n")
    return head + yaml_text(frozen_spec_data(spec, gains))

#: gains.json's ``plant_note`` (and the design table's row) for a single-input plant whose A is
#: not nilpotent
PLANT_NOTE = ("A is not nilpotent (not an integrator chain): K0 makes A + B K0 nilpotent; the "
              "sampled schemes act on the real plant, and `homdisc certify` certifies the "
              "consistent scheme at the spec's h on certify.radius_range")

__all__ = ["PLANT_NOTE", "DesignRun", "compute_design", "design_gains", "run_design",
           "design_of"]


#: designs kept per process by the content of their inputs (A, B, μ, ρ, X, Y, method,
#: objective, normalization, blocks): every stage of a batch case, and the cases of a sweep
#: over h or over the noise, share one SDP solve
DESIGN_CACHE_SIZE = 32
_DESIGN_CACHE: OrderedDict[str, Any] = OrderedDict()


def design_of(spec: Any) -> Any:
    """The design of a loaded spec (``design_controller`` or, multi-input,
    ``design_blocks``), computed once per process for the same inputs (designs are values:
    callers do not modify them). h does not enter the design.

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec

    Returns
    -------
    Design or MultiDesign
    """
    if spec.is_multi:
        from ..synthesis.multi import design_blocks

        kw, fn = spec.multi_design_kwargs(), design_blocks
    else:
        from ..synthesis.design import design_controller

        kw, fn = spec.design_kwargs(), design_controller
    key = content_hash({"multi": spec.is_multi, **kw})
    hit = _DESIGN_CACHE.get(key)
    if hit is not None:
        _DESIGN_CACHE.move_to_end(key)
        return hit
    d = fn(**kw)
    _DESIGN_CACHE[key] = d
    while len(_DESIGN_CACHE) > DESIGN_CACHE_SIZE:
        _DESIGN_CACHE.popitem(last=False)
    return d


def compute_design(spec: Any, allow_large: bool = False, out_dir: str | Path | None = None
                   ) -> DesignRun:
    """Design the controller of a loaded spec (nothing is written). Refuses (BudgetError,
    before any work) a design whose estimated cost exceeds the limits of
    :mod:`homdisc_cli.spec.budget` unless ``allow_large``.

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
        A loaded spec (single- or multi-input).
    allow_large : bool, optional
        Skip the resource estimate of :mod:`homdisc_cli.spec.budget` (``--allow-large``);
        otherwise a request over the limits raises BudgetError before any work.
    out_dir : str or Path, optional
        Where the files will go (for the output-size limit only).

    Returns
    -------
    DesignRun
        ``summary`` is the gains dict with ``name``; ``design`` the ``Design`` (or
        ``MultiDesign``).

    Raises
    ------
    HomdiscError
        When the design cannot be done (the CLI maps it to exit 2).
    """
    from ..spec import budget

    budget.check(budget.design_estimate(spec), f"{budget.where(spec)}design", out_dir, allow_large)
    t0 = time.perf_counter()
    design = design_of(spec)
    gains = {"name": spec.name, **design.to_dict()}
    tf = gains.get("transform")
    if isinstance(tf, dict) and tf.get("T") is not None:
        gains["T"] = tf["T"]  # the contract's name (x = T z); details under `transform`
    # the plant (per block for multi-input, so --gains can check it) and the run metadata
    if spec.is_multi:
        for b, (Ai, Bi) in zip(gains["blocks"], spec.block_arrays(), strict=True):
            b["A"], b["B"] = Ai.tolist(), Bi.tolist()
    else:
        gains["A"], gains["B"] = spec.A, spec.B
    if not spec.is_multi and not design.nilpotent:
        gains["plant_note"] = PLANT_NOTE
    gains.update(run_metadata(spec, design))
    return DesignRun(name=str(spec.name), summary=gains, design=design,
                     wall_time_s=time.perf_counter() - t0)


def design_gains(spec: Any, allow_large: bool = False) -> dict[str, Any]:
    """The gains dict of a loaded spec (``gains.json`` content, with ``name``).

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
        A loaded spec.
    allow_large : bool, optional
        Skip the resource estimate of :mod:`homdisc_cli.spec.budget` (``--allow-large``);
        otherwise a request over the limits raises BudgetError before any work.

    Returns
    -------
    dict
    """
    return compute_design(spec, allow_large=allow_large).summary


def run_design(spec: Any, out_dir: str | Path | None, allow_large: bool = False
               ) -> DesignRun:
    """Design the controller of ``spec`` and write gains.json / gains.yaml to ``out_dir``.

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
        A loaded spec.
    out_dir : str or Path or None
        Output directory; nothing is written when None (or when the design fails).
    allow_large : bool, optional
        Skip the resource estimate of :mod:`homdisc_cli.spec.budget` (``--allow-large``);
        otherwise a request over the limits raises BudgetError before any work.

    Returns
    -------
    DesignRun
        ``exit_code`` is 0 (unpacks as ``gains, exit_code``).

    Raises
    ------
    HomdiscError
        When the design cannot be done (the CLI maps it to exit 2).
    """
    od = (OutputDir(out_dir, command=COMMAND, inputs=spec_inputs(spec))
          if out_dir is not None else None)
    run = compute_design(spec, allow_large=allow_large, out_dir=out_dir)
    if od is not None:
        od.json("gains.json", run.summary)
        od.yaml("gains.yaml", run.summary)
        od.text(FROZEN_SPEC, frozen_text(spec, run.summary))
        od.commit()
        run.files = ["gains.json", "gains.yaml", FROZEN_SPEC]
    return run
