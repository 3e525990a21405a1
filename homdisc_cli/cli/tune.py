"""``homdisc tune``."""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from ..tune.search import DEFAULT_BUDGET
from . import EXIT_CHECK_FAILED, app, fail, guarded
from . import options as opt


@app.command()
@guarded
def tune(
    spec: Path = opt.SPEC_OR_DIR_ARG,
    out: Path = opt.OUT_OPT,
    budget: float | None = typer.Option(
        None, "--budget", help="Time budget of the search in seconds, a deadline (spec: "
        f"tune.budget, default {DEFAULT_BUDGET:g}).", show_default=False,
    ),
    max_evaluations: int | None = typer.Option(
        None, "--max-evaluations", min=1, help="At most this many objective evaluations per "
        "block (spec: tune.max_evaluations; default: no limit but the time budget). When "
        "this count is what stops the search, the result is the same on any machine.",
        show_default=False,
    ),
    allow_large: bool = opt.ALLOW_LARGE_OPT,
    sets: list[str] | None = opt.SET_OPT,
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
    no_progress: bool = opt.NO_PROGRESS_OPT,
) -> None:
    """Search the designs that solve the linear matrix inequality (10) (and μ, ρ in the
    ranges of the spec's tune section) for one whose consistent discretization is
    certified by Theorem 5: the smallest k*, then the largest margin.

    Writes tuned.yaml (the spec with the found mu, rho, design X, Y: give it to
    `homdisc certify` / `homdisc simulate`), certificate.json of the final full-grid
    check, tune_trace.csv and tune_search.png. Exit 0: certified; 1: not (the files hold
    the best design reached); 2: bad input.
    """
    from ..app.tune import run_tune
    from ..output.tables import certificate_table

    rep = opt.Report(quiet, as_json, no_progress)
    s = opt.load(spec, sets, allow_large=allow_large)
    if budget is not None and not budget > 0:
        fail(f"--budget: must be a positive number of seconds (got {budget})")
    with _tune_progress(rep.progress) as cb:
        cert, code = run_tune(s, out, budget=budget, progress=cb,
                              allow_large=allow_large, max_evaluations=max_evaluations)
    rep.print(certificate_table(cert, f"tune: {s.name}"))
    t = cert["tune"]

    def _m(x):
        return "-" if x is None else f"{x:.4g}"

    for i, b in enumerate(t["blocks"], start=1):
        st = b["start"]
        rep.print(
            (f"block {i}: " if len(t["blocks"]) > 1 else "")
            + f"start (the spec's design): k* = {st['kstar'] or 'none'}, worst "
            f"{_m(st.get('worst'))}, margin {_m(st['margin'])}"
            + f"; tuned: mu = {b['mu']:.4g}, rho = {b['rho']:.4g}, k* = {b['kstar'] or 'none'}, "
            f"worst {_m(b.get('worst'))}, margin {_m(b['margin'])}; {b['evaluations']} "
            f"evaluations, {b['full_checks']} full-grid checks"
            + {"time": " (stopped by the time budget)",
               "evaluations": " (stopped by the evaluation budget)"}.get(b.get("stopped_by"), "")
        )
    rep.print("(worst: max ‖Θ_k* v‖_d, below 1 wanted; margin: the normalized margin, "
              "min (1 − ‖Θ_k* v‖_d)/δ, above 0 wanted)")
    rep.print(f"tune: {t['wall_s']:.1f} s")
    rep.print(cert["verdict"])
    rep.echo(f"wrote {out}/ ({cert['wall_time_s']:.2f} s)")
    rep.summary(cert)
    if code:
        hint = ""
        if s.tune is None or s.tune.mu is None:
            hint = ("; μ was kept at the spec's value: let tune search a range, e.g. "
                    "--set 'tune.mu=[-0.6, -0.2]' (μ closer to 0 certifies more easily)")
        opt.check_failed(f"{s.source}: no certified design found (the files hold the best "
                         f"design reached){hint}", EXIT_CHECK_FAILED)


def _tune_progress(enabled: bool):
    """A context manager yielding a progress callback (status dict) that shows the best
    k*, margin and μ on stderr, or None."""
    import contextlib

    @contextlib.contextmanager
    def _noop():
        yield None

    if not enabled or not sys.stderr.isatty():
        return _noop()

    @contextlib.contextmanager
    def _bar():
        from rich.console import Console
        from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

        with Progress(SpinnerColumn(), TextColumn("[bold]tune[/bold] {task.description}"),
                      TimeElapsedColumn(), console=Console(stderr=True),
                      transient=True) as prog:
            task = prog.add_task("starting", total=None)

            def cb(st: dict) -> None:
                best = (f"best k* = {st['kstar']}, margin {st['margin']:.3g} at "
                        f"μ = {st['best_mu']:.4g}" if st.get("certified") else "not yet certified")
                prog.update(task, description=f"{st.get('evaluations')} evaluations, "
                            f"μ = {st.get('mu')}; {best}; {st.get('phase', '')}")

            yield cb

    return _bar()
