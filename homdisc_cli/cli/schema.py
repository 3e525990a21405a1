"""``homdisc schema``."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from . import app, guarded
from . import options as opt

SCHEMA_FILE = "homdisc.schema.json"


@app.command()
@guarded
def schema(
    out: Path | None = typer.Option(
        None, "--out", "-o",
        help=f"Write the JSON Schema to this file (a directory: DIR/{SCHEMA_FILE}) "
        "instead of stdout.",
    ),
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
    no_progress: bool = opt.NO_PROGRESS_OPT,
) -> None:
    """Print the JSON Schema of the YAML spec (with --json or without -o: on stdout)."""
    from ..errors import HomdiscError
    from ..output.outdir import json_text, write_json
    from ..spec.config import spec_json_schema

    sch = spec_json_schema()
    if out is None or as_json:
        sys.stdout.write(json_text(sch))
    if out is not None:
        target = out / SCHEMA_FILE if out.is_dir() else out
        if not target.parent.is_dir():
            if target.parent.exists():
                raise HomdiscError(f"{target.parent}: not a directory")
            target.parent.mkdir(parents=True, exist_ok=True)
        try:
            write_json(target, sch)
        except OSError as exc:  # never show the temporary file of the atomic write
            raise HomdiscError(f"{target}: cannot write ({exc.strerror or exc})") from None
        if not (quiet or as_json):
            typer.echo(f"wrote {target}")
