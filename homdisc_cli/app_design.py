"""The ``design`` command's logic, callable without the CLI (used by ``cli.design`` and
``homdisc batch``).

:func:`run_design` designs the controller of a loaded spec (Theorem thm:hom_control; per
block for a multi-input spec) and writes ``gains.json`` and ``gains.yaml`` (SPEC §14) into
``out_dir`` only after the computation succeeded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .output import OutputDir

__all__ = ["design_gains", "run_design"]


def design_gains(spec: Any) -> dict[str, Any]:
    """Run the design for a loaded spec; returns the gains dict (SPEC §14) with ``name``."""
    if spec.is_multi:
        from .multi import design_blocks

        gains = design_blocks(**spec.multi_design_kwargs()).to_dict()
    else:
        from .design import design_controller

        gains = design_controller(**spec.design_kwargs()).to_dict()
    return {"name": spec.name, **gains}


def run_design(spec: Any, out_dir: str | Path | None) -> tuple[dict[str, Any], int]:
    """Design the controller of ``spec`` and write gains.json / gains.yaml to ``out_dir``
    (nothing is written when ``out_dir`` is None).

    Returns ``(gains, exit_code)``; the exit code is 0 (a design that cannot be done raises
    :class:`~homdisc_cli.errors.HomdiscError`, which the CLI maps to exit 2).
    """
    od = OutputDir(out_dir) if out_dir is not None else None
    gains = design_gains(spec)
    if od is not None:
        od.json("gains.json", gains)
        od.yaml("gains.yaml", gains)
        od.commit()
    return gains, 0
