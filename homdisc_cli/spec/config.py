"""Loading the YAML spec: :func:`load_spec` (a file or a design directory, with ``--set``
overrides), :func:`parse_spec` (data already read) and :func:`spec_json_schema`.

Every error is one line ``<file>: <field path>: <reason>``, raised as
:class:`~homdisc_cli.errors.SpecError`. The models themselves are in
:mod:`homdisc_cli.spec.models`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from ..core.text import field_path, one_line
from ..errors import FieldError, SpecError
from .models import Spec
from .yamlfile import read_yaml, yaml_error_message

__all__ = [
    "load_spec",
    "parse_spec",
    "spec_json_schema",
    "FROZEN_SPEC",
    "MAX_LISTED_ERRORS",
]


# ----------------------------------------------------------------------------
# loading


#: at most this many validation errors are listed in one message
MAX_LISTED_ERRORS = 5


def _model_at(loc: tuple[Any, ...]) -> type[BaseModel] | None:
    """The spec model whose keys are valid at ``loc`` (a pydantic error location)."""
    import typing

    def models_in(ann: Any) -> list[type[BaseModel]]:
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            return [ann]
        return [m for a in typing.get_args(ann) for m in models_in(a)]

    model: type[BaseModel] = Spec
    for part in loc:
        if isinstance(part, int):
            continue
        f = model.model_fields.get(str(part))
        found = models_in(f.annotation) if f is not None else []
        if not found:
            return None
        model = found[0]
    return model


def _one_error(e: dict[str, Any]) -> tuple[str, str, bool]:
    """(field, reason, is_unknown_key) of one pydantic error."""
    loc = tuple(e.get("loc", ()))
    exc = (e.get("ctx") or {}).get("error")
    if isinstance(exc, FieldError):
        base = field_path(loc)
        return (f"{base}.{exc.field}" if base else exc.field), exc.reason, False
    # a union member's name in the location (mu: float | list[float]) is not a field
    while loc and isinstance(loc[-1], str) and loc[-1] in ("float", "int", "list[float]",
                                                            "list[int]", "str", "none"):
        loc = loc[:-1]
    field = field_path(loc) or "spec"
    reason = e.get("msg", "invalid")
    if reason.startswith("Value error, "):
        reason = reason[len("Value error, "):]
    kind = e.get("type")
    if kind == "extra_forbidden":
        import difflib

        model = _model_at(loc[:-1])
        names = list(model.model_fields) if model is not None else []
        close = difflib.get_close_matches(str(loc[-1]), names, n=1, cutoff=0.6) if loc else []
        hint = f"did you mean '{close[0]}'?" if close else (
            "not part of the spec, whose keys here are " + ", ".join(names) if names else "typo?")
        return field, f"unknown key ({hint})", True
    if kind == "missing":
        reason = "required key is missing"
    return field, reason, False


def _validation_message(err: ValidationError, source: str) -> str:
    """One line listing the validation errors (unknown keys first, one per field, at most
    :data:`MAX_LISTED_ERRORS`)."""
    seen: dict[str, tuple[str, bool]] = {}
    for e in err.errors():
        field, reason, unknown = _one_error(e)
        if field not in seen:
            seen[field] = (reason, unknown)
    items = sorted(seen.items(), key=lambda kv: not kv[1][1])  # stable: unknown keys first
    shown = "; ".join(f"{f}: {r}" for f, (r, _) in items[:MAX_LISTED_ERRORS])
    more = len(items) - MAX_LISTED_ERRORS
    tail = f" (and {more} more error(s))" if more > 0 else ""
    return one_line(f"{source}: {shown}{tail}")


def _yaml_message(err: yaml.YAMLError, source: str) -> str:
    return yaml_error_message(err, source)


def parse_spec(data: Any, source: str = "<spec>", default_name: str | None = None) -> Spec:
    """Validate already-parsed spec data (a dict); errors as one-line SpecError.

    Parameters
    ----------
    data : dict
        The spec data (as read from YAML).
    source : str, optional
        Where the data came from (the file name), the prefix of error messages.
    default_name : str, optional
        ``name`` when the data has none (default ``"spec"``).

    Returns
    -------
    Spec

    Raises
    ------
    SpecError
        One line ``<source>: <field>: <reason>``.
    """
    if data is None:
        raise SpecError(f"{source}: empty spec")
    if not isinstance(data, dict):
        raise SpecError(
            f"{source}: top level must be a mapping of spec keys, got {type(data).__name__}"
        )
    try:
        spec = Spec.model_validate(data)
    except ValidationError as e:
        raise SpecError(_validation_message(e, source)) from None
    spec._source = source
    if spec.name is None:
        spec.name = default_name or "spec"
    return spec


#: the spec with the designed X, Y filled in, written by ``homdisc design`` beside gains.json
FROZEN_SPEC = "frozen.yaml"


def load_spec(path: str | Path, overrides: Any = None, allow_large: bool = False) -> Spec:
    """Read and validate a YAML spec file (:func:`homdisc_cli.spec.yamlfile.read_yaml`: safe
    loading only, duplicate keys, size / depth / alias / list limits, regular files only).

    Parameters
    ----------
    path : str or Path
        The spec file, or a directory written by ``homdisc design`` (its ``frozen.yaml``,
        the spec with the designed X, Y filled in, is read).
    overrides : sequence of "KEY=VALUE" or mapping, optional
        Dotted overrides (``--set``) applied before validation
        (:mod:`homdisc_cli.spec.overrides`).
    allow_large : bool, optional
        Raise the reader's size limits (``--allow-large``).

    Returns
    -------
    Spec
        The validated spec; ``name`` defaults to the file stem.

    Raises
    ------
    SpecError
        One line ``<file>: <field>: <reason>`` for an unreadable or oversized file,
        invalid YAML, a duplicate key or an invalid field.
    """
    p = Path(path)
    if p.is_dir():  # an output directory of `homdisc design`: its frozen design
        if not (p / FROZEN_SPEC).is_file():
            raise SpecError(
                f"{path}: is a directory without {FROZEN_SPEC} (give a YAML spec file, or a "
                "directory written by `homdisc design`)"
            )
        p = p / FROZEN_SPEC
    source = str(p)
    data = read_yaml(p, source, allow_large=allow_large)
    if overrides:
        from .overrides import apply_overrides

        data = apply_overrides(data, overrides, source)
    spec = parse_spec(data, source=source, default_name=p.stem)
    try:
        spec._sha256 = hashlib.sha256(p.read_bytes()).hexdigest()
    except OSError:
        spec._sha256 = None
    if overrides:
        spec._overrides = (
            [f"{k}={v}" for k, v in overrides.items()] if isinstance(overrides, dict)
            else [str(o) for o in overrides]
        )
    return spec


def spec_json_schema() -> dict[str, Any]:
    """JSON Schema of the spec (pydantic's, with a title and $schema)."""
    schema = Spec.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "homdisc spec"
    return schema
