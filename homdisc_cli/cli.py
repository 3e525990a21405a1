"""The ``homdisc`` command line (typer). Thin: no math here.

Adding a command (simulate, certify, batch, ...)::

    @app.command()
    @guarded
    def simulate(spec: Path = SPEC_ARG, out: Path = OUT_OPT) -> None:
        s = load_spec(spec)
        result = my_module.run(s)              # compute everything first
        od = OutputDir(out)                    # nothing written yet
        od.json("summary.json", result.summary)
        od.commit()                            # now create the dir and write

``@guarded`` (below ``@app.command()``) turns a :class:`HomdiscError`, a
pydantic ``ValidationError``, a YAML error or an ``OSError`` into one line
``error: <reason>`` on stderr and exit code 2 (no traceback). Use
``fail(msg, EXIT_CHECK_FAILED)`` when the command ran but the checked property
failed (exit 1, SPEC §14). Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import typer
import yaml
from pydantic import ValidationError

from . import __version__
from .config import load_spec, spec_json_schema
from .errors import HomdiscError
from .output import json_text, write_json

EXIT_OK = 0
EXIT_CHECK_FAILED = 1  # the command ran, the property checked does not hold
EXIT_BAD_INPUT = 2  # bad input or usage (typer's own usage errors also exit 2)

app = typer.Typer(
    name="homdisc",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help=(
        "Consistent discretization of finite/fixed-time homogeneous controllers "
        "(Polyakov, Efimov, Ping): design the controller, certify and simulate its "
        "sampled-time schemes, from a YAML spec. Exit codes: 0 ok, 1 a checked "
        "property failed, 2 bad input."
    ),
)

F = TypeVar("F", bound=Callable[..., Any])

# shared argument / option declarations for commands
SPEC_ARG = typer.Argument(..., help="YAML spec file (see `homdisc schema`).", show_default=False)
OUT_OPT = typer.Option(Path("out"), "--out", "-o", help="Output directory (created on success).")


def _one_line(msg: Any) -> str:
    return " ".join(str(msg).split()) or "unknown error"


def fail(message: Any, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print ``error: <message>`` (one line) to stderr and exit with ``code``."""
    typer.echo(f"error: {_one_line(message)}", err=True)
    raise typer.Exit(code)


def error_message(exc: BaseException) -> str:
    """One-line description of an expected (user-facing) error."""
    if isinstance(exc, ValidationError):
        e = exc.errors()[0]
        loc = ".".join(str(p) for p in e.get("loc", ())) or "input"
        return _one_line(f"{loc}: {e.get('msg', 'invalid')}")
    if isinstance(exc, yaml.YAMLError):
        return _one_line(f"invalid YAML: {exc}")
    if isinstance(exc, OSError):
        where = exc.filename or ""
        what = exc.strerror or str(exc)
        return _one_line(f"{where}: {what}" if where else what)
    return _one_line(exc)


def guarded(fn: F) -> F:
    """Decorator for every command: expected errors → one line on stderr, exit 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except (HomdiscError, ValidationError, yaml.YAMLError, OSError) as exc:
            fail(error_message(exc), EXIT_BAD_INPUT)
        except KeyboardInterrupt:
            fail("interrupted", 130)

    return wrapper  # type: ignore[return-value]


def console() -> Any:
    """A rich console on stdout (imported lazily)."""
    from rich.console import Console

    return Console(highlight=False, soft_wrap=False)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"homdisc {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """homdisc command line."""


# ----------------------------------------------------------------------------
# formatting helpers (presentation only)


def _num(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)):
        return f"{x:.6g}"
    return str(x)


def _vec(v: Any) -> str:
    return "[" + ", ".join(_num(e) for e in v) + "]"


def _mat(M: Any) -> str:
    """diag(...) for a diagonal matrix, else rows."""
    rows = [list(r) for r in M]
    if all(e == 0 for r in rows for e in r):
        return f"0 ({len(rows)}×{len(rows[0]) if rows else 0})"
    k = len(rows)
    square = all(len(r) == k for r in rows)
    if square and all(rows[i][j] == 0 for i in range(k) for j in range(k) if i != j):
        return "diag(" + ", ".join(_num(rows[i][i]) for i in range(len(rows))) + ")"
    return "[" + "; ".join(", ".join(_num(e) for e in r) for r in rows) + "]"


_DESIGN_ROWS = [
    ("source", "source", _num),
    ("objective", "objective", _num),
    ("mu", "mu", _num),
    ("rho", "rho", _num),
    ("n_tilde", "n_tilde", _num),
    ("G_d", "Gd", _mat),
    ("K0", "K0", _mat),
    ("K", "K", _mat),
    ("alpha", "alpha", _num),
    ("beta", "beta", _num),
    ("LMI residual", "lmi_residual", _num),
    ("LMI residual (given X, Y)", "lmi_residual_given", _num),
    ("min eig X", "x_min_eig", _num),
    ("min eig G_dX+XG_dᵀ", "gdx_min_eig", _num),
    ("Assumption 1", "assumption1", _num),
]


def _design_table(title: str, gains: dict[str, Any]) -> Any:
    from rich.table import Table

    blocks = gains.get("blocks")
    parts = blocks if isinstance(blocks, list) and blocks else [gains]
    table = Table(title=title, show_header=len(parts) > 1, title_justify="left")
    table.add_column("quantity", style="bold")
    for i in range(len(parts)):
        table.add_column(f"block {i + 1}" if len(parts) > 1 else "value", overflow="fold")
    for label, key, fmt in _DESIGN_ROWS:
        if not any(key in p for p in parts):
            continue
        cells = []
        for p in parts:
            v = p.get(key)
            try:
                cells.append("-" if v is None else fmt(v))
            except (TypeError, ValueError, IndexError):
                cells.append(str(v))
        table.add_row(label, *cells)
    return table


# ----------------------------------------------------------------------------
# commands


def _design(spec: Any) -> dict[str, Any]:
    """Run the design for a loaded spec; returns the gains dict (SPEC §14)."""
    from .app_design import design_gains

    return design_gains(spec)


@app.command()
@guarded
def design(spec: Path = SPEC_ARG, out: Path = OUT_OPT) -> None:
    """Design the homogeneous controller (Theorem thm:hom_control).

    Writes gains.json and gains.yaml (mu, rho, G0, Gd, K0, K, P, X, Y, alpha,
    beta, lmi_residual, n_tilde; per block under `blocks` for multi-input).
    """
    from .app_design import run_design

    s = load_spec(spec)
    gains, code = run_design(s, out)
    con = console()
    con.print(_design_table(f"design: {s.name}", gains))
    con.print("wrote " + ", ".join(str(out / f) for f in ("gains.json", "gains.yaml")))
    if code:
        raise typer.Exit(code)


@app.command()
@guarded
def schema(
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Write the JSON Schema to this file instead of stdout."
    ),
) -> None:
    """Print the JSON Schema of the YAML spec."""
    sch = spec_json_schema()
    if out is None:
        sys.stdout.write(json_text(sch))
    else:
        out.parent.mkdir(parents=True, exist_ok=True)
        write_json(out, sch)
        typer.echo(f"wrote {out}")


@app.command()
@guarded
def batch(
    paths: list[str] = typer.Argument(
        ..., help="Spec files, directories (their *.yaml / *.yml) or globs.", show_default=False
    ),
    out: Path = OUT_OPT,
    stages: str = typer.Option(
        "design,certify,simulate", "--stages", help="Comma-separated stages to run per case."
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", help="Local worker processes (default: all cores; 1 = in-process)."
    ),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address (needs the `dask` extra)."
    ),
    fail_on_divergence: bool = typer.Option(
        False, "--fail-on-divergence", help="A diverging simulation fails its case (exit 1)."
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
) -> None:
    """Run design + certify + simulate for many specs (and sweeps), in parallel.

    Writes OUT/<case>/ per case, OUT/summary.{csv,json,md} and OUT/junit.xml
    (one testcase per case). Exit 2 if any case errored (bad spec, stage error),
    else 1 if any certificate fails (or, with --fail-on-divergence, a simulation
    diverges), else 0.
    """
    from .batch import run_batch

    result = run_batch(
        paths, out, stages=stages, jobs=jobs, scheduler=scheduler,
        fail_on_divergence=fail_on_divergence, progress=not no_progress,
    )
    t = result["totals"]
    typer.echo(
        f"{t['cases']} case(s): {t['ok']} ok, {t['failed']} failed, {t['error']} error "
        f"({t['wall_time_s']:.1f} s); wrote {out / 'summary.md'}, {out / 'junit.xml'}"
    )
    for row in result["cases"]:
        if row["status"] != "ok":
            msg = str(row.get("error") or row.get("failure"))
            named = msg.startswith((row["name"], str(row.get("source"))))
            where = "" if named else f"{row['name']}: "
            typer.echo(f"{row['status']}: {where}{msg}", err=True)
    if result.exit_code:
        raise typer.Exit(result.exit_code)


def _simulate_table(title: str, summary: dict[str, Any]) -> Any:
    from rich import box
    from rich.table import Table

    def g(x: Any) -> str:
        return "-" if x is None else f"{x:.4g}"

    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, padding=(0, 1),
                  pad_edge=False)
    for col in ("scheme", "settled at", "final ‖x‖₂", "max ‖x‖₂", "residual", "diverged"):
        table.add_column(col, justify="left" if col == "scheme" else "right", no_wrap=True)
    for name, m in summary.get("schemes", {}).items():
        div = f"at t = {g(m.get('diverged_at'))}" if m.get("diverged") else "no"
        table.add_row(
            name, g(m.get("settling_time")), g(m.get("final_norm")), g(m.get("max_norm")),
            g(m.get("residual_amplitude")), div,
        )
    return table


@app.command()
@guarded
def simulate(
    spec: Path = SPEC_ARG,
    out: Path = OUT_OPT,
    scheme: list[str] | None = typer.Option(
        None, "--scheme", "-s",
        help="Scheme to simulate (repeatable): explicit, full, consistent, semi_implicit, "
        "continuous. Default: the spec's simulation.schemes.",
    ),
    explicit_vs_consistent: bool = typer.Option(
        False, "--explicit-vs-consistent",
        help="Compare the explicit and the consistent schemes (the paper's figures).",
    ),
    fmt: str = typer.Option("png", "--format", help="Figure format: png or pdf."),
    fail_on_divergence: bool = typer.Option(
        False, "--fail-on-divergence", help="Exit 1 when a simulated scheme diverges."
    ),
    t_final: float | None = typer.Option(
        None, "--t-final", help="Horizon (overrides simulation.t_final)."
    ),
    intersample: int | None = typer.Option(
        None, "--intersample",
        help="Exact points recorded inside each sample for smooth plots "
        "(overrides simulation.intersample).",
    ),
) -> None:
    """Simulate the sampled-time schemes (SPEC §9, §11).

    Writes trajectory_<scheme>.csv (t,x1..xn,u1..um), summary.json (per scheme:
    settling_time, final_norm, max_norm, residual_amplitude, diverged, diverged_at)
    and comparison.png|pdf (one column per scheme). A divergence is reported, not
    raised; with --fail-on-divergence it makes the exit code 1.
    """
    from .app_simulate import run_simulate

    s = load_spec(spec)
    summary, code = run_simulate(
        s, out, schemes=scheme, fmt=fmt, fail_on_divergence=fail_on_divergence,
        intersample=intersample, t_final=t_final, explicit_vs_consistent=explicit_vs_consistent,
    )
    for w in summary.get("warnings", []):
        typer.echo(f"warning: {w}", err=True)
    con = console()
    con.print(_simulate_table(f"simulate: {s.name} (h = {_num(summary.get('h'))})", summary))
    typer.echo(f"wrote {out}/: " + ", ".join(summary.get("files", [])))
    if code:
        div = [k for k, m in summary.get("schemes", {}).items() if m.get("diverged")]
        fail("diverged: " + ", ".join(div), EXIT_CHECK_FAILED)


@app.command()
@guarded
def certify(
    spec: Path = SPEC_ARG,
    out: Path = OUT_OPT,
    delta_points: int | None = typer.Option(
        None, "--delta-points", min=2, help="δ grid points on (0, r*] (spec: certify.delta_points)."
    ),
    sphere_points: int | None = typer.Option(
        None, "--sphere-points", min=1, help="Unit-sphere samples (spec: certify.sphere_points)."
    ),
    k_max: int | None = typer.Option(
        None, "--k-max", min=1, help="Largest k tried for k* (spec: certify.k_max)."
    ),
    seed: int | None = typer.Option(
        None, "--seed", min=0, help="Seed of the sphere samples (spec: certify.seed)."
    ),
    no_progress: bool = typer.Option(False, "--no-progress", help="No progress bar."),
) -> None:
    """Certify the consistent discretization (Theorem thm:consistency, Remark rem:feas).

    Prints ĥ, the radius and r*, the k* = 1 test (λ_min(Δ(δ)) on the δ grid) and the
    k* found from the sampled trajectories Θ_k(δ,v)v with its margin; writes
    certificate.json, lambda_min.csv/png and theta_worst.csv/png. Exit 0: the condition
    holds on the grid; 1: no k* ≤ k_max found; 2: bad input or a plant outside
    Assumptions 1-2.
    """
    from .app_certify import certificate_table, run_certify

    s = load_spec(spec)
    cert, code = run_certify(
        s, out, delta_points=delta_points, sphere_points=sphere_points, k_max=k_max,
        seed=seed, progress=not no_progress,
    )
    con = console()
    con.print(certificate_table(cert, f"certify: {s.name}"))
    con.print(cert["verdict"])
    typer.echo(f"wrote {out}/ ({cert['wall_time_s']:.2f} s)")
    if code:
        fail("certificate does not hold on the grid (no k* <= k_max found)", EXIT_CHECK_FAILED)


def main() -> None:
    """Console-script entry point."""
    app(prog_name="homdisc")


if __name__ == "__main__":  # pragma: no cover
    main()
