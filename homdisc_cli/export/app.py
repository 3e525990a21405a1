"""The ``export`` command's logic, callable without the CLI (no typer here).

:func:`run_export` designs the controller of a loaded spec, generates ``NAME.h``,
``NAME.c``, ``NAME_test.c`` and ``README.md`` (:mod:`.codegen`), optionally verifies them
(:mod:`.verify`: compiled with the system C compiler in a temporary directory, compared with
the Python reference, closed loop, ns per call; the result also goes to ``verify.json`` and
the README), and writes the files through :class:`~homdisc_cli.output.outdir.OutputDir` only after
everything succeeded.

Exit code: 1 when ``verify`` ran and a check failed, else 0 (also when verification was
skipped because no C compiler exists; the summary says why).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..app.runs import ExportRun
from ..output.outdir import OutputDir, spec_inputs
from .codegen import check_options, check_prefix, default_prefix, generate
from .readme import readme_text
from .tables import plant_tables

__all__ = ["ExportRun", "compute_export", "run_export"]


def compute_export(spec: Any, scheme: str = "consistent", precision: str = "double",
                   prefix: str | None = None, verify: bool = False, source: str | None = None,
                   states: int = 10000, timing: bool = True,
                   allow_large: bool = False) -> ExportRun:
    """Generate (and with ``verify`` check) the C code of ``spec``'s controller; no I/O
    outside a temporary directory. With ``verify``, the closed-loop run (two simulations
    of the spec's run) is checked against the limits of :mod:`homdisc_cli.spec.budget` before
    any work (BudgetError), unless ``allow_large``.

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    scheme : str, optional
        ``consistent`` (default) or ``explicit``.
    precision : str, optional
        ``double`` (default) or ``single``.
    prefix : str, optional
        Prefix of every generated C name (default: from the spec's name).
    verify : bool, optional
        Compile the code with the system C compiler and compare it with the Python
        controller.
    source : str, optional
        The spec's file name, written into the generated comments.
    states : int, optional
        Number of test states of the verification.
    timing : bool, optional
        Measure the time per call when verifying.
    allow_large : bool, optional
        Skip the resource checks made before any work.
    """
    if verify and getattr(spec, "simulation", None) is not None:
        from ..spec import budget

        est = budget.simulate_estimate(spec, ["python", "c"], float(spec.simulation.t_final), 0)
        est.output_bytes = 0.0  # the trajectories are compared, not written
        budget.check(est, f"{budget.where(spec)}export --verify (closed loop)", None,
                     allow_large)
    prefix = check_prefix(prefix) if prefix else default_prefix(spec.name)
    src = source or str(getattr(spec, "source", None) or spec.name or "a spec")
    check_options(scheme, precision)
    pt = plant_tables(spec, scheme=scheme)
    gen = generate(pt, prefix, scheme, precision, source=src)
    rep = None
    if verify:
        from .verify import verify_export

        rep = verify_export(gen, pt, spec, count=states, timing=timing)
        gen.files["README.md"] = readme_text(pt, prefix, scheme, precision, src,
                                             verify=_readme_verify(rep))
    summary: dict[str, Any] = {
        "name": spec.name,
        "prefix": prefix,
        "scheme": scheme,
        "precision": precision,
        "n": pt.n,
        "m": pt.m,
        "h": pt.h,
        "entry_point": f"int {prefix}_control(const double x[{pt.n}], double u[{pt.m}])",
        "files": list(gen.files) + (["verify.json"] if rep is not None else []),
        "verify": rep.to_dict() if rep is not None else None,
    }
    return ExportRun(name=str(spec.name), summary=summary, generated=gen, tables=pt,
                     verify=rep)


def _readme_verify(rep) -> dict:
    if rep.skipped:
        return {"skipped": rep.skipped}
    c, t = rep.comparison, rep.ns_per_call
    out = {
        "states compared": f"{c['compared']} of {c['states']} (‖x‖ from "
                           f"{c['norm_range'][0]:.3g} to {c['norm_range'][1]:.3g}, and 0)",
        "max relative error vs the Python reference": f"{c['max_rel_error']:.3g} "
                                                      f"(tolerance {rep.tolerance:g})",
        "worst-case Newton iterations measured": c["max_newton_iters"],
        "compiler": f"{rep.compiler} {rep.cflags}",
    }
    if t:
        out["ns per call (median, ‖x‖ in 1e-3..1e3)"] = f"{t['typical']['median']:.0f}"
    if rep.closed_loop is not None:
        cl = rep.closed_loop
        out["closed loop settling time (C / Python)"] = (
            f"{cl['settling_time_c']} / {cl['settling_time_python']}")
    out["verdict"] = "passed" if rep.passed else "FAILED"
    return out


def run_export(spec: Any, out_dir: str | Path | None, scheme: str = "consistent",
               precision: str = "double", prefix: str | None = None, verify: bool = False,
               source: str | None = None, states: int = 10000,
               timing: bool = True, allow_large: bool = False) -> ExportRun:
    """Export ``spec``'s controller as C to ``out_dir`` (nothing is written when it is None
    or when anything fails). Returns the :class:`~homdisc_cli.app.runs.ExportRun` (it unpacks
    as ``summary, exit_code``).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    out_dir : str or Path or None
        Output directory (None: compute only, write nothing).
    scheme : str, optional
        ``consistent`` (default) or ``explicit``.
    precision : str, optional
        ``double`` (default) or ``single``.
    prefix : str, optional
        Prefix of every generated C name (default: from the spec's name).
    verify : bool, optional
        Compile the code with the system C compiler and compare it with the Python
        controller.
    source : str, optional
        The spec's file name, written into the generated comments.
    states : int, optional
        Number of test states of the verification.
    timing : bool, optional
        Measure the time per call when verifying.
    allow_large : bool, optional
        Skip the resource checks made before any work.
    """
    od = (OutputDir(out_dir, command="export", inputs=spec_inputs(spec))
          if out_dir is not None else None)
    run = compute_export(spec, scheme=scheme, precision=precision, prefix=prefix,
                         verify=verify, source=source, states=states, timing=timing,
                         allow_large=allow_large)
    if od is not None:
        for name, text in run.generated.files.items():
            od.text(name, text)
        if run.verify is not None:
            od.json("verify.json", run.verify.to_dict())
        od.commit()
        run.files = list(run.generated.files) + (["verify.json"] if run.verify else [])
    return run
