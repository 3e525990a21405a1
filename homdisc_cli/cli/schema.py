"""``homdisc schema``."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from . import app, guarded


@app.command()
@guarded
def schema(
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Write the JSON Schema to this file instead of stdout."
    ),
) -> None:
    """Print the JSON Schema of the YAML spec."""
    from ..config import spec_json_schema
    from ..output import json_text, write_json

    sch = spec_json_schema()
    if out is None:
        sys.stdout.write(json_text(sch))
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json(out, sch)
        typer.echo(f"wrote {out}")
