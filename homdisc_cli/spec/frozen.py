"""Frozen designs: reuse a design without solving the SDP again.

- ``homdisc design SPEC -o OUT`` also writes ``OUT/frozen.yaml``: the spec with
  ``design.X``, ``design.Y`` (per block under ``design.blocks_override`` for a multi-input
  spec) filled in (:func:`frozen_spec_data`). Every command accepts ``OUT`` in place of a
  spec file (:func:`homdisc_cli.spec.config.load_spec` reads ``OUT/frozen.yaml``).
- ``--gains OUT/gains.json`` on certify / simulate (:func:`apply_gains`): the X, Y of a
  ``gains.json`` replace the spec's design after checking that they were designed for
  the spec's A, B, μ, ρ and still satisfy the linear matrix inequality on it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..core import constants as _C
from ..errors import HomdiscError, SpecError
from .config import FROZEN_SPEC

__all__ = ["FROZEN_SPEC", "GAINS_FILE", "frozen_spec_data", "apply_gains", "read_gains"]

GAINS_FILE = "gains.json"
_REL = 1e-9  # relative tolerance when comparing μ, ρ, A, B with the gains file's values


def frozen_spec_data(spec: Any, gains: dict[str, Any]) -> dict[str, Any]:
    """The spec's data (what the user wrote, plus any ``--set``) with the designed X, Y
    filled in, ready to be written as YAML and read back by :func:`load_spec`.

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    gains : dict
        The gains.json content of its design.
    """
    data = spec.model_dump(mode="json", exclude_unset=True)
    design = {k: v for k, v in (data.get("design") or {}).items()
              if k not in ("X", "Y", "blocks_override", "objective", "method", "gamma")}
    if spec.is_multi:
        design["blocks_override"] = [{"X": b["X"], "Y": b["Y"]} for b in gains["blocks"]]
    else:
        design["X"], design["Y"] = gains["X"], gains["Y"]
    data["design"] = design
    return data


def read_gains(path: str | Path) -> tuple[Path, dict[str, Any]]:
    """(file, content) of a gains.json (a directory means its gains.json).

    Parameters
    ----------
    path : str or Path
        A gains.json, or a design directory holding one.
    """
    p = Path(path)
    if p.is_dir():
        p = p / GAINS_FILE
    from .yamlfile import read_text

    if not p.exists():
        raise SpecError(f"{p}: no such file (--gains expects a gains.json written by "
                        "`homdisc design`)")
    # the one reader of input files: regular files only (no FIFO, no /dev/zero), size cap
    text = read_text(p, f"{p} (--gains)", allow_large=True,
                     expected="a gains.json written by `homdisc design`")
    try:
        data = json.loads(text)
    except (RecursionError, ValueError) as exc:
        raise SpecError(f"{p}: not a readable gains.json ({' '.join(str(exc).split())})") \
            from None
    if not isinstance(data, dict):
        raise SpecError(f"{p}: not a gains.json (top level is not a mapping)")
    return p, data


def _same(a: Any, b: Any) -> bool:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return False
    scale = max(float(np.max(np.abs(a), initial=0.0)), float(np.max(np.abs(b), initial=0.0)),
                _C.SCALE_FLOOR)
    return bool(np.max(np.abs(a - b), initial=0.0) <= _REL * scale)


def _check_part(where: Path, part: dict, label: str, A, B, mu: float, rho: float) -> None:
    for key in ("X", "Y", "mu", "rho"):
        if key not in part:
            raise SpecError(f"{where}: {label}{key}: missing (not a gains.json of homdisc design)")
    for key, want in (("mu", mu), ("rho", rho)):
        if not _same(part[key], want):
            raise SpecError(
                f"{where}: {label}{key}: the gains were designed for {key} = {part[key]:g}, "
                f"the spec has {want:g}"
            )
    for key, want in (("A", A), ("B", B)):
        if key in part and not _same(part[key], want):
            raise SpecError(f"{where}: {label}{key}: the gains were designed for another {key} "
                            "than the spec's")


def apply_gains(spec: Any, path: str | Path) -> Any:
    """The spec with the X, Y of the gains file ``path`` as its given design.

    Checked: single/multi-input like the spec; μ, ρ (per block) equal to the spec's; A, B
    equal to the spec's when the gains file records them; the linear matrix inequality
    holds for the spec's plant (the residual check of a given X, Y). Any mismatch is a
    :class:`SpecError` naming the gains file.

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    path : str or Path
        A gains.json, or a design directory holding one.
    """
    from .config import parse_spec

    where, g = read_gains(path)
    multi = bool(g.get("multi_input"))
    if multi != spec.is_multi:
        kind = "multi-input" if multi else "single-input"
        raise SpecError(f"{where}: holds a {kind} design, the spec {spec.source} does not")
    if multi:
        blocks = g.get("blocks") or []
        if len(blocks) != len(spec.block_sizes):
            raise SpecError(f"{where}: blocks: {len(blocks)} blocks, the spec has "
                            f"{len(spec.block_sizes)}")
        for i, ((Ai, Bi), b, mu, rho) in enumerate(zip(spec.block_arrays(), blocks,
                                                       spec.mu_values, spec.rho_values,
                                                       strict=True)):
            _check_part(where, b, f"blocks[{i}].", Ai, Bi, mu, rho)
    else:
        _check_part(where, g, "", spec.A_array(), spec.B_array(), spec.mu_values[0],
                    spec.rho_values[0])
    data = frozen_spec_data(spec, g)
    try:
        new = parse_spec(data, source=spec.source, default_name=spec.name)
        if new.is_multi:
            from ..synthesis.multi import design_blocks

            design_blocks(**new.multi_design_kwargs())
        else:
            from ..synthesis.design import design_controller

            design_controller(**new.design_kwargs())
    except HomdiscError as exc:
        msg = str(exc)
        if msg.startswith(spec.source + ": "):
            msg = msg[len(spec.source) + 2:]
        raise SpecError(f"{where}: {msg}") from None
    new._sha256 = spec.sha256
    new._overrides = spec.overrides
    new._gains_file = str(where)
    return new
