"""The ``tune`` command's logic (files, no typer): search the design family of a spec for
a certified consistent discretization (:func:`homdisc_cli.tune.search.tune_design`; per block
for a multi-input spec) and write, only after everything was computed:

- ``tuned.yaml``: the input spec with the found ``mu``, ``rho`` and ``design.X``,
  ``design.Y`` (per block under ``design.blocks_override`` for a multi-input spec), so
  that ``homdisc certify tuned.yaml`` and ``homdisc simulate tuned.yaml`` use it;
- ``certificate.json``: the final check, computed exactly as ``homdisc certify
  tuned.yaml`` computes it (from the written X, Y, on the spec's full certify grid),
  plus a ``tune`` section (start vs result, evaluations, nearest certified μ);
- ``tune_trace.csv``: one row per objective evaluation
  (``block,evaluation,phase,mu,rho,kstar,score,full_check,certified,t``);
- ``tune_search.png``: the score of every evaluation (below k_max = certified on the
  coarse grid) and μ along the search.

Exit code 0 when the final certificate holds, 1 when not (the files then hold the best
design reached); bad input raises :class:`~homdisc_cli.errors.HomdiscError` (exit 2).
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import HomdiscError
from ..output.outdir import OutputDir, spec_inputs
from .runs import TuneRun

__all__ = ["run_tune", "compute_tune", "tune_kwargs"]

def tune_kwargs(spec: Any, budget: float | None = None,
                max_evaluations: int | None = None) -> dict[str, Any]:
    """Keyword arguments of :func:`homdisc_cli.tune.search.tune_design` from a loaded spec (its
    ``tune:`` and ``certify:`` sections; ``budget`` and ``max_evaluations`` override
    ``tune.budget`` and ``tune.max_evaluations``).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    budget : float, optional
        Overrides the spec's ``tune.budget``.
    max_evaluations : int, optional
        Overrides the spec's ``tune.max_evaluations``.
    """
    from ..spec.models import TuneSpec

    t = spec.tune if spec.tune is not None else TuneSpec()
    cs = spec.certify
    if max_evaluations is not None and not (isinstance(max_evaluations, int)
                                            and max_evaluations >= 1):
        raise HomdiscError(f"max_evaluations: must be an integer >= 1 (got {max_evaluations!r})")
    kw: dict[str, Any] = {
        "mu_range": None if t.mu is None else tuple(t.mu),
        "rho_range": None if t.rho is None else tuple(t.rho),
        "budget": t.budget if budget is None else float(budget),
        "max_evaluations": t.max_evaluations if max_evaluations is None else max_evaluations,
        "seed": t.seed,
        "delta_points": cs.delta_points,
        "sphere_points": cs.sphere_points,
        "k_max": cs.k_max,
        "delta_min_fraction": cs.delta_min_fraction,
        "certify_seed": cs.seed,
    }
    if not (kw["budget"] > 0 and math.isfinite(kw["budget"])):
        raise HomdiscError(f"budget: must be a positive number of seconds (got {budget})")
    return kw


def compute_tune(spec: Any, budget: float | None = None,
                 progress: Callable[[dict], None] | None = None,
                 allow_large: bool = False,
                 max_evaluations: int | None = None) -> dict[str, Any]:
    """Tune every block of ``spec``; returns the tuned raw spec, the results and the final
    certify run (nothing is written). Refused before any work (BudgetError) when one
    certification of the full grid alone exceeds the limits of :mod:`homdisc_cli.spec.budget`
    (the search runs several), unless ``allow_large``.

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    budget : float, optional
        Wall-clock deadline in seconds (default: the spec's).
    progress : callable, optional
        Called with a status dict after each evaluation.
    allow_large : bool, optional
        Skip the resource checks made before any work.
    max_evaluations : int, optional
        Objective evaluations per block (default: the spec's ``tune.max_evaluations``).
    """
    from ..spec import budget as _budget
    from ..spec.config import parse_spec
    from ..tune.search import tune_design
    from .certify import compute_certify

    kw = tune_kwargs(spec, budget, max_evaluations)
    est = _budget.certify_estimate(spec, kw["delta_points"], kw["sphere_points"], kw["k_max"])
    _budget.check(est, f"{_budget.where(spec)}tune (one certification of the full grid)",
                  None, allow_large)
    # the budget is a deadline: it must hold at least the check of the starting design
    # and the final check (two certifications of the full grid), estimated before work
    if not allow_large and 2.0 * est.time_s > kw["budget"]:
        raise _budget.BudgetError(
            f"{_budget.where(spec)}tune: a budget of {kw['budget']:g} s cannot hold the two "
            f"certifications of the full grid every tune runs (the starting design and the "
            f"final check, about {2.0 * est.time_s:.3g} s estimated); raise --budget "
            "(tune.budget) or reduce certify.delta_points / sphere_points, or pass "
            "--allow-large to run anyway"
        )
    t0 = time.perf_counter()
    raw = spec.model_dump(exclude_unset=True, exclude_none=True)
    raw.pop("tune", None)  # written back below unchanged
    blocks = spec.block_arrays()
    mus, rhos = list(spec.mu_values), list(spec.rho_values)
    if not spec.is_multi:
        from ..core.linalg import is_nilpotent

        if not is_nilpotent(np.asarray(blocks[0][0], dtype=float)):
            raise HomdiscError(
                f"{spec.source}: A: tune searches the design family with the scale-free "
                "certificate of an integrator chain (A nilpotent); for this plant the "
                "certificate depends on h and on the range of ‖x‖_d, and tune does not use it "
                "yet: run `homdisc certify` (at the spec's h on certify.radius_range) for a "
                "given design, and change mu, rho or design.X/Y by hand")
    results = []
    deadline = t0 + kw["budget"]
    if spec.is_multi:
        mk = spec.multi_design_kwargs()
        starts = [dict(X=None if ov is None else ov[0], Y=None if ov is None else ov[1])
                  for ov in mk["overrides"]]
        common = {k: mk[k] for k in ("normalization", "objective", "method")}
    else:
        dk = spec.design_kwargs()
        starts = [dict(X=dk["X"], Y=dk["Y"])]
        common = {k: dk[k] for k in ("normalization", "objective", "method")}
    for i, (Ai, Bi) in enumerate(blocks):
        left = max(deadline - time.perf_counter(), 1.0)
        per = left / (len(blocks) - i)

        def cb(st, i=i):
            if progress is not None:
                progress({**st, "block": i + 1, "blocks": len(blocks)})

        try:
            # room is kept for the final check below (one full grid of every block)
            r = tune_design(Ai, Bi, mus[i], rhos[i], progress=cb, reserve_checks=1,
                            start={**common, **starts[i]}, **{**kw, "budget": per})
        except HomdiscError as exc:
            if len(blocks) > 1:
                raise type(exc)(f"block {i + 1}: {exc}") from exc
            raise
        results.append(r)

    design = dict(raw.get("design", {}))
    design.pop("objective", None)
    design.pop("method", None)
    if len(blocks) == 1:
        r = results[0]
        raw["mu"], raw["rho"] = float(r.mu), float(r.rho)
        design["X"] = r.design.X.tolist()
        design["Y"] = r.design.Y.tolist()
    else:
        raw["mu"] = [float(r.mu) for r in results]
        raw["rho"] = [float(r.rho) for r in results]
        design["blocks_override"] = [{"X": r.design.X.tolist(), "Y": r.design.Y.tolist()}
                                     for r in results]
    raw["design"] = design
    if spec.tune is not None:
        raw["tune"] = spec.tune.model_dump(exclude_none=True)
    tuned = parse_spec(copy.deepcopy(raw), source="tuned.yaml", default_name=spec.name)
    # the final check: exactly what `homdisc certify tuned.yaml` computes
    run = compute_certify(tuned, progress=False)
    tune_section = {
        "certified": run.holds,
        "budget_s": kw["budget"],
        "max_evaluations": kw["max_evaluations"],
        "seed": kw["seed"],
        "mu_range": None if kw["mu_range"] is None else list(kw["mu_range"]),
        "rho_range": None if kw["rho_range"] is None else list(kw["rho_range"]),
        "wall_s": time.perf_counter() - t0,
        "blocks": [r.summary() for r in results],
    }
    if len(results) == 1:
        tune_section.update({k: v for k, v in results[0].summary().items()
                             if k in ("start", "nearest_mu", "evaluations", "full_checks",
                                      "stopped_by", "stopped_by_budget", "mu_tried",
                                      "gamma")})
    run.certificate["tune"] = tune_section
    return {"raw": raw, "results": results, "run": run, "tune": tune_section}


def _trace_csv(results) -> str:
    lines = ["block,evaluation,phase,mu,rho,kstar,score,full_check,certified,t"]
    for b, r in enumerate(results, start=1):
        t0 = r.trace[0]["t"] if r.trace else 0.0
        for row in r.trace:
            k = "" if row["kstar"] is None else str(row["kstar"])
            sc = "" if not math.isfinite(row["score"]) else repr(float(row["score"]))
            lines.append(",".join([
                str(b), str(row["evaluation"]), row["phase"].replace(",", ";"),
                repr(float(row["mu"])), repr(float(row["rho"])), k, sc,
                str(bool(row["full_check"])).lower(), str(bool(row["certified"])).lower(),
                f"{row['t'] - t0:.3f}",
            ]))
    return "\n".join(lines) + "\n"


def _figure(results, k_max: int, title: str):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 5.5))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    for b, r in enumerate(results, start=1):
        ev = np.array([row["evaluation"] for row in r.trace], dtype=float)
        sc = np.array([row["score"] if math.isfinite(row["score"]) else np.nan
                       for row in r.trace])
        mu = np.array([row["mu"] for row in r.trace])
        lab = f"block {b}" if len(results) > 1 else None
        if ev.size:
            ax1.plot(ev, sc, ".", label=lab)
            cert = np.array([row["certified"] for row in r.trace], dtype=bool)
            if np.any(cert):
                ax1.plot(ev[cert], sc[cert], "*", ms=12, color="tab:green",
                         label="certified on the full grid" if b == 1 else None)
            ax2.plot(ev, mu, ".-", lw=0.8)
    ax1.axhline(k_max, color="tab:red", lw=0.8, ls="--",
                label=f"k_max = {k_max} (below: some k ≤ k_max passes)")
    ax1.set_ylabel("score: (k* − 1) + max‖Θ_k* v‖_d")
    ax1.set_yscale("symlog", linthresh=max(2 * k_max, 10))
    ax1.legend(loc="upper right", fontsize=8)
    ax2.set_ylabel("μ")
    ax2.set_xlabel("objective evaluation")
    ax1.set_title(title)
    fig.tight_layout()
    return fig


def run_tune(spec: Any, out_dir: str | Path | None, budget: float | None = None,
             progress: Callable[[dict], None] | None = None, allow_large: bool = False,
             max_evaluations: int | None = None) -> TuneRun:
    """Tune ``spec`` and write the files of the module docstring into ``out_dir``
    (nothing is written when it is None, or when the computation fails).
    Returns the :class:`~homdisc_cli.app.runs.TuneRun` (its ``summary`` is the certificate
    dict with its ``tune`` section; it unpacks as ``summary, exit_code``).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    out_dir : str or Path or None
        Output directory (None: compute only, write nothing).
    budget : float, optional
        Wall-clock deadline in seconds (default: the spec's ``tune.budget``).
    progress : callable, optional
        Called with a status dict after each evaluation.
    allow_large : bool, optional
        Skip the resource checks made before any work.
    max_evaluations : int, optional
        Objective evaluations per block (default: the spec's ``tune.max_evaluations``).
    """
    from ..output.outdir import yaml_text
    from .certify import stage_files

    # the output directory is checked (and locked) before the search starts
    od = OutputDir(out_dir, command="tune", inputs=spec_inputs(spec)) if out_dir is not None \
        else None
    try:
        res = compute_tune(spec, budget, progress, allow_large=allow_large,
                           max_evaluations=max_evaluations)
    except BaseException:
        if od is not None:
            od.close()
        raise
    run = res["run"]
    if od is not None:
        head = ("# written by `homdisc tune`: the input spec with the tuned mu, rho and "
                "design X, Y\n")
        od.text("tuned.yaml", head + yaml_text(res["raw"]))
        cert_files = stage_files(run, od)
        od.text("tune_trace.csv", _trace_csv(res["results"]))
        od.figure("tune_search.png", _figure(res["results"], spec.certify.k_max,
                                             f"homdisc tune: {spec.name}"), dpi=110)
        od.commit()
    out = dict(run.certificate)
    out["wall_time_s"] = res["tune"]["wall_s"]
    tr = TuneRun(name=str(spec.name), summary=out, wall_time_s=res["tune"]["wall_s"],
                 certify_run=run)
    if od is not None:
        tr.files = ["tuned.yaml", *cert_files, "tune_trace.csv", "tune_search.png"]
    return tr
