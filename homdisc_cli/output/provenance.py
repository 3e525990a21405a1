"""Run metadata recorded in every ``gains.json``, ``certificate.json`` and ``summary.json``:
which homdisc produced it, from which spec file (path and sha256 of its bytes), with which
overrides, and the design's gain K, so a result can be traced back and re-checked.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["run_metadata", "design_K"]


def content_hash(obj: Any) -> str:
    """sha256 of a value made of arrays, numbers, strings, lists and dicts: equal exactly
    when the contents are (floats by their exact bits, arrays with their shapes); the key of
    the per-process design and certificate caches.

    Parameters
    ----------
    obj : Any

    Returns
    -------
    str
        Hex digest.
    """
    import hashlib

    hsh = hashlib.sha256()

    def feed(v: Any) -> None:
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v, dtype=float)
            hsh.update(f"a{a.shape}".encode())
            hsh.update(a.tobytes())
        elif isinstance(v, dict):
            for k in sorted(v):
                hsh.update(f"k{k}".encode())
                feed(v[k])
        elif isinstance(v, (list, tuple)):
            hsh.update(f"l{len(v)}".encode())
            for e in v:
                feed(e)
        elif isinstance(v, float):
            hsh.update(f"f{v.hex()}".encode())
        else:
            hsh.update(f"r{v!r}".encode())

    feed(obj)
    return hsh.hexdigest()


def design_K(design_or_multi: Any) -> Any:
    """K of a design (1×n list of rows), or one K per block for a multi-input design.

    Parameters
    ----------
    design_or_multi : Design or MultiDesign
        The design.
    """
    designs = getattr(design_or_multi, "designs", None)
    if designs is not None:
        return [np.asarray(d.K, dtype=float).tolist() for d in designs]
    return np.asarray(design_or_multi.K, dtype=float).tolist()


def run_metadata(spec: Any, design_or_multi: Any = None) -> dict[str, Any]:
    """``{"homdisc_version", "spec_path", "spec_sha256", "overrides", "K"}`` (and
    ``gains_path`` when the design came from ``--gains``) for a loaded
    spec (``spec_sha256`` is None for a spec not read from a file; ``overrides`` lists the
    ``--set`` assignments applied on top of the file; ``K`` only when a design is given).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    design_or_multi : Design or MultiDesign, optional
        The design whose K is recorded.
    """
    from .. import __version__

    meta: dict[str, Any] = {
        "homdisc_version": __version__,
        "spec_path": str(getattr(spec, "source", "<spec>")),
        "spec_sha256": getattr(spec, "sha256", None),
        "overrides": list(getattr(spec, "overrides", []) or []),
    }
    gains_file = getattr(spec, "_gains_file", None)
    if gains_file:
        meta["gains_path"] = gains_file
    if design_or_multi is not None:
        meta["K"] = design_K(design_or_multi)
    return meta
