"""The ``simulate`` command's logic, callable without the CLI (used by ``cli.simulate`` and
``homdisc batch``). No typer here.

:func:`compute_simulate` designs the controller of a loaded spec, builds the requested
sampled-time schemes and simulates each (:func:`homdisc_cli.simulation.simulate.simulate`, with the
spec's perturbation and measurement noise). :func:`run_simulate` then writes, only after
everything was computed (docs/outputs.md):

- ``trajectory_<scheme>.csv``: header ``t,x1..xn,u1..um``, one row per sample t_k; u_k is
  the input held on [t_k, t_{k+1}) (for ``continuous``: u(x(t_k)), the instantaneous
  input), and the final row repeats the last input (no input follows the last sample).
  A diverged run stops at the sample where it was detected.
- ``trajectory_<scheme>_dense.csv`` (only with ``intersample`` > 0): ``t,x1..xn`` at the
  samples and the exact inter-sample points;
- ``summary.json``: ``name``, ``h``, ``schemes: {<scheme>: {settling_time, final_norm,
  max_norm, residual_amplitude, diverged, diverged_at, ...}}``, ``warnings`` and the run
  parameters;
- ``comparison.png`` (or ``.pdf``): the paper's layout, one column per scheme;
- with ``runs`` N > 1 (a Monte Carlo study, :mod:`homdisc_cli.simulation.montecarlo`):
  ``runs_<scheme>.csv`` (one row per run: its x0 and metrics), ``summary.json → runs``
  (percentiles of every metric per scheme) and ``runs.png`` (percentile bands of ‖x_k‖₂
  and the histogram of settling times).

Exit code: 1 when ``fail_on_divergence`` and some scheme diverged, else 0 (bad input
raises :class:`~homdisc_cli.errors.HomdiscError`; the CLI maps it to exit 2).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from ..core import constants as _C
from ..core.homogeneity import fixed_time_bound, settling_time, time_to_level
from ..core.text import vec
from ..errors import SpecError
from ..output.outdir import OutputDir, spec_inputs
from ..output.provenance import run_metadata
from ..registry import SAMPLER_SCHEMES, SCHEMES, check_name
from ..schemes import multi
from ..simulation.montecarlo import MAX_RUNS, PERCENTILES, RunsResult, draw_x0, simulate_runs
from ..simulation.noise import ROLE_MEASUREMENT, ROLE_PERTURBATION, signal_from_spec
from ..simulation.simulate import SimResult, block_metrics, simulate
from .runs import SimulateRun

#: the command name under which the outputs are listed in the manifest
COMMAND = "simulate"

__all__ = [
    "FORMATS",
    "SimulateRun",
    "select_schemes",
    "compute_simulate",
    "run_simulate",
    "summary_of",
    "runs_summary",
    "RUN_METRICS",
]

FORMATS = ("png", "pdf")
EXPLICIT_VS_CONSISTENT = ("explicit", "consistent")
METRIC_KEYS = (
    "settling_time", "final_norm", "max_norm", "residual_amplitude", "max_input", "diverged",
    "diverged_at", "diverged_reason", "steps",
)

NOT_NILPOTENT_WARNING = (
    "A is not nilpotent: the design makes A + B K0 nilpotent and the continuous loop "
    "x' = Ax + B(K0x + K(x)) homogeneous; the full scheme reproduces it exactly at every nth "
    "sample (on the real sampled plant), the consistent and explicit schemes include K0x. "
    "Homogeneity of the sampled plant is lost, so what holds for one h says nothing about "
    "another: `homdisc certify` checks the consistent scheme at this h on a range of ‖x‖_d "
    "(deadbeat ball near 0 proven for mu < 0, decrease outside on a grid)"
)


def select_schemes(spec: Any, schemes=None, explicit_vs_consistent: bool = False) -> list[str]:
    """The schemes to run, in order, without duplicates.

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
    schemes : sequence of str, optional
        E.g. repeated ``--scheme``.
    explicit_vs_consistent : bool, optional
        Put explicit, consistent first (``--explicit-vs-consistent``).

    Returns
    -------
    list of str
        ``schemes`` and/or the pair; else the spec's ``simulation.schemes``.

    Raises
    ------
    SpecError
        An unknown scheme name (the message lists the valid ones).
    """
    names: list[str] = []
    if explicit_vs_consistent:
        names.extend(EXPLICIT_VS_CONSISTENT)
    if schemes:
        names.extend(schemes)
    if not names:
        names = list(spec.require_simulation().schemes)
    out: list[str] = []
    for s in names:
        check_name(s, SCHEMES, "scheme", field="schemes")
        if s not in out:
            out.append(s)
    return out


def _build(spec: Any, names: list[str], warnings: list[str]):
    """(A, B, {name: scheme}, hnorm function or None, extra summary fields)."""
    h = float(spec.h)
    from .design import design_of

    if spec.is_multi:
        md = design_of(spec)
        schemes = {nm: multi.make_multi_scheme(nm, md, h) for nm in names}
        return md.A, md.B, schemes, None, {"multi": md}
    from ..schemes.sampling import Sampler, make_scheme

    d = design_of(spec)
    if not d.nilpotent:
        warnings.append(NOT_NILPOTENT_WARNING)
    sampler = Sampler(d, h) if any(nm in SAMPLER_SCHEMES for nm in names) else None
    schemes = {nm: make_scheme(nm, d, h, sampler) for nm in names}

    def hnorm(x):
        with np.errstate(over="ignore"):
            return d.dil.norm(np.asarray(x, dtype=float))

    return d.A, d.B, schemes, hnorm, {"design": d}


def _block_states(md, X: np.ndarray) -> list[np.ndarray]:
    """[x_i(t_k)] per block (in block coordinates): (N, n_i) each."""
    Z = X if md.transform is None else md.transform.to_z(X)
    return [Z[:, s] for s in md.slices]


def first_time_below(t: np.ndarray, values: np.ndarray, level: float) -> float | None:
    """The first sample time t_k with values[k] ≤ level (None if never)."""
    idx = np.flatnonzero(np.asarray(values, dtype=float)[: len(t)] <= level)
    return float(t[idx[0]]) if idx.size else None


def theory_of(design, r0: float) -> dict[str, Any]:
    """What Theorem 3 promises the continuous closed loop from ‖x0‖_d = r0 (homogeneity
    module): μ < 0: the settling time T(x0) = ‖x0‖_d^{−μ}/(−μρ); μ > 0: the time to enter
    ‖x‖_d ≤ 1 from x0 and the bound 1/(ρμ) valid from any x0."""
    mu, rho = float(design.mu), float(design.rho)
    out: dict[str, Any] = {"mu": mu, "rho": rho, "hnorm_x0": r0}
    if mu < 0:
        out["settling_time"] = settling_time(r0, mu, rho)
        out["statement"] = (
            "the continuous closed loop reaches x = 0 exactly at T(x0) = ‖x0‖_d^(−μ)/(−μρ)"
        )
    else:
        out["time_to_unit_ball"] = time_to_level(r0, 1.0, mu, rho)
        out["time_to_unit_ball_bound"] = fixed_time_bound(mu, rho, 1.0)
        out["statement"] = (
            "the continuous closed loop enters ‖x‖_d ≤ 1 within 1/(ρμ) from any x0 (and "
            "converges to 0 only asymptotically, so a settling time below a tolerance "
            "grows like tol^(−μ))"
        )
    return out


def _block_metrics(md, res: SimResult, tol: float) -> list[dict]:
    Z = res.x if md.transform is None else md.transform.to_z(res.x)
    return block_metrics(res.t, Z, md.blocks, tol)


def compute_simulate(
    spec: Any,
    schemes=None,
    intersample: int | None = None,
    t_final: float | None = None,
    explicit_vs_consistent: bool = False,
    allow_large: bool = False,
    out_dir: str | Path | None = None,
    progress: Any = False,
    runs: int | None = None,
) -> SimulateRun:
    """Design, build the schemes and simulate them (no I/O). See the module docstring.
    Refuses (BudgetError, before any work) a run whose estimated cost exceeds the limits
    of :mod:`homdisc_cli.spec.budget` unless ``allow_large``.

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
        A loaded spec.
    schemes : list of str, optional
        Schemes to run (default: the spec's ``simulation.schemes``).
    intersample : int, optional
        Exact points recorded inside each sample (overrides ``simulation.intersample``).
    t_final : float, optional
        Horizon (overrides ``simulation.t_final``).
    explicit_vs_consistent : bool, optional
        Run the explicit and the consistent schemes first.
    allow_large : bool, optional
        Skip the resource estimate of :mod:`homdisc_cli.spec.budget` (``--allow-large``);
        otherwise a request over the limits raises BudgetError before any work.
    out_dir : str or Path, optional
        Where the files will go (for the output-size limit only).
    progress : bool or callable, optional
        True for a progress bar on a terminal, or a callback ``cb(done, total, desc)``
        (done/total in samples over all schemes).
    runs : int, optional
        Number of Monte Carlo runs (overrides ``simulation.runs``; 1 = the nominal run
        only). Runs > 1 need ``simulation.x0_set`` or random noise.

    Returns
    -------
    SimulateRun

    Raises
    ------
    HomdiscError
        Bad input, or a design / scheme that cannot be built.
    """
    t0 = time.perf_counter()
    sim = spec.require_simulation()
    h = float(spec.h)
    names = select_schemes(spec, schemes, explicit_vs_consistent)
    T = float(sim.t_final if t_final is None else t_final)
    if not np.isfinite(T) or T <= 0:
        raise SpecError(f"t_final: must be a positive number (got {t_final})")
    if T < h * (1 - _C.REL_SLACK):
        raise SpecError(f"t_final: must be at least one sampling period h = {h:g} (got {T:g})")
    J = int(sim.intersample if intersample is None else intersample)
    if J < 0:
        raise SpecError(f"intersample: must be >= 0 (got {J})")
    N = int(sim.runs if runs is None else runs)
    if not 1 <= N <= MAX_RUNS:
        raise SpecError(f"runs: must be an integer in [1, {MAX_RUNS}] (got {runs})")
    from ..spec import budget

    est = budget.simulate_estimate(spec, names, T, J, runs=N)
    budget.check(est, f"{budget.where(spec)}simulate", out_dir, allow_large)
    noise = spec.noise
    pert = signal_from_spec(noise.perturbation if noise else None, ROLE_PERTURBATION)
    meas = signal_from_spec(noise.measurement if noise else None, ROLE_MEASUREMENT)

    if N > 1 and sim.x0_set is None and not any(
            sg is not None and sg.held for sg in (pert, meas)):
        raise SpecError("runs: a Monte Carlo study of N > 1 runs needs simulation.x0_set "
                        "or random noise (uniform or gaussian); otherwise every run is the "
                        "same")
    warnings: list[str] = []
    from ..output.progress import given, progress_bar

    ctx = given(progress) if callable(progress) else progress_bar(
        bool(progress), "simulate", "design", "")
    results: dict[str, SimResult] = {}
    hnorms: dict[str, np.ndarray] = {}
    with ctx as cb:
        A, B, built, hnorm, extra = _build(spec, names, warnings)
        x0 = spec.x0_array()
        channel = spec.perturbation_channel()
        for i, nm in enumerate(names):
            hook = None
            if cb is not None:
                def hook(k, K, i=i, nm=nm):
                    cb(i * K + k, len(names) * K, nm)
            res = simulate(A, B, h, built[nm], x0, T, perturbation=pert, measurement=meas,
                           settle_tol=sim.settle_tol, divergence_bound=sim.divergence_bound,
                           intersample=J, channel=channel, progress=hook)
            results[nm] = res
            if hnorm is not None:
                hnorms[nm] = hnorm(res.x)
        mc: dict[str, RunsResult] = {}
        if N > 1:
            dsg = extra.get("design")
            xs = sim.x0_set.model_dump() if sim.x0_set is not None else None
            X0 = draw_x0(x0, N, xs, None if dsg is None else dsg.dil)
            for i, nm in enumerate(names):
                hook = None
                if cb is not None:
                    def hook(k, K, i=i, nm=nm):
                        cb(i * K + k, len(names) * K, f"{nm}, {N} runs")
                mc[nm] = simulate_runs(
                    A, B, h, built[nm], X0, T, perturbation=pert, measurement=meas,
                    settle_tol=sim.settle_tol, divergence_bound=sim.divergence_bound,
                    channel=channel, P=None if dsg is None else dsg.P, progress=hook)
    summary = summary_of(spec, results, h=h, t_final=T, intersample=J, pert=pert, meas=meas,
                         warnings=warnings)
    dsg = extra.get("multi", extra.get("design"))
    summary.update(run_metadata(spec, dsg))
    if "multi" in extra:
        md = extra["multi"]
        for nm, res in results.items():
            summary["schemes"][nm]["blocks"] = _block_metrics(md, res, sim.settle_tol)
        summary["theory"] = {"blocks": [
            theory_of(d, float(d.dil.norm(z[0])))
            for d, z in zip(md.designs, _block_states(md, x0[None, :]), strict=True)
        ]}
        for nm, res in results.items():
            for blk, d, zs in zip(summary["schemes"][nm]["blocks"], md.designs,
                                  _block_states(md, res.x), strict=True):
                with np.errstate(over="ignore"):
                    blk["time_to_unit_ball"] = first_time_below(res.t, d.dil.norm(zs), 1.0)
    else:
        d = extra["design"]
        summary["theory"] = theory_of(d, float(hnorm(x0)))
        for nm, res in results.items():
            summary["schemes"][nm]["time_to_unit_ball"] = first_time_below(
                res.t, hnorms[nm], 1.0)
    if mc:
        summary["runs"] = runs_summary(mc, sim.x0_set)
    title = f"{spec.name}: μ = {vec(spec.mu)}, ρ = {vec(spec.rho)}, h = {h:g}"
    if pert is not None or meas is not None:
        title += " (with " + " and ".join(
            w for w, s in (("perturbation", pert), ("measurement noise", meas)) if s
        ) + ")"
    return SimulateRun(name=str(spec.name), summary=summary, h=h, t_final=T, results=results,
                       hnorms=hnorms, warnings=warnings, title=title, runs=mc,
                       wall_time_s=time.perf_counter() - t0)


#: the per-run metrics of runs_<scheme>.csv and summary.json → runs, in column order
RUN_METRICS = ("settling_time", "time_to_unit_ball", "residual_amplitude", "max_norm",
               "max_input", "final_norm", "diverged_at")


# times are sample times k·h, written like the trajectories' t column
_RUN_FMT = {"settling_time": "%.12g", "time_to_unit_ball": "%.12g", "diverged_at": "%.12g"}


def runs_summary(mc: dict, x0_set=None) -> dict[str, Any]:
    """``summary.json → runs``: per scheme, the distribution of every run metric
    (:meth:`~homdisc_cli.simulation.montecarlo.RunsResult.distribution`) and the count of
    diverged and
    settled runs.

    Parameters
    ----------
    mc : dict
        ``{scheme: RunsResult}``.
    x0_set : X0SetSpec, optional
        The spec's ``simulation.x0_set``.

    Returns
    -------
    dict
    """
    first = next(iter(mc.values()))
    return {
        "runs": first.runs,
        "x0_set": None if x0_set is None else x0_set.model_dump(exclude_none=True),
        "percentiles": list(PERCENTILES),
        "schemes": {
            nm: {
                "diverged": int(np.sum(r.metrics["diverged"])),
                "settled": int(np.sum(np.isfinite(r.metrics["settling_time"]))),
                **{k: r.distribution(k) for k in RUN_METRICS},
            }
            for nm, r in mc.items()
        },
    }


def summary_of(spec, results, h, t_final, intersample, pert, meas, warnings) -> dict[str, Any]:
    """The ``summary.json`` dict (the contract's keys first).

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
    results : dict
        ``{scheme: SimResult}``.
    h, t_final : float
        Sampling period and horizon.
    intersample : int
        Exact points recorded inside each sample.
    pert, meas : noise.Signal or None
        Perturbation and measurement noise.
    warnings : list of str

    Returns
    -------
    dict
    """
    sim = spec.require_simulation()
    return {
        "name": spec.name,
        "h": h,
        "schemes": {nm: {k: r.metrics.get(k) for k in METRIC_KEYS} for nm, r in results.items()},
        "warnings": list(warnings),
        "t_final": t_final,
        "x0": list(map(float, sim.x0)),
        "mu": spec.mu,
        "rho": spec.rho,
        "settle_tol": sim.settle_tol,
        "divergence_bound": sim.divergence_bound,
        "intersample": intersample,
        "noise": {
            "perturbation": pert.describe() if pert is not None else None,
            "measurement": meas.describe() if meas is not None else None,
            "perturbation_channel": _channel_text(spec),
        },
    }


def _channel_text(spec) -> Any:
    pert = spec.noise.perturbation if spec.noise is not None else None
    return None if pert is None else pert.channel


def _stage(run: SimulateRun, od: OutputDir, fmt: str, overlay: bool = False) -> list[str]:
    names = []
    for nm, r in run.results.items():
        n, m = r.x.shape[1], r.u.shape[1]
        header = ["t"] + [f"x{i + 1}" for i in range(n)] + [f"u{j + 1}" for j in range(m)]
        fname = f"trajectory_{nm}.csv"
        fmt_cols = ["%.12g"] + ["%.17g"] * (n + m)  # t_k = k h is rounded to 12 digits
        od.csv(fname, header, np.column_stack([r.t, r.x, r.u_rows()]), fmt=fmt_cols)
        names.append(fname)
        if r.t_dense is not None:
            fname = f"trajectory_{nm}_dense.csv"
            od.csv(fname, ["t"] + [f"x{i + 1}" for i in range(n)],
                   np.column_stack([r.t_dense, r.x_dense]), fmt=["%.15g"] + ["%.17g"] * n)
            names.append(fname)
    from ..output.plotting import comparison_figure, overlay_figure

    settle_tol = float(run.summary.get("settle_tol", _C.SETTLE_TOL))
    draw = overlay_figure if overlay else comparison_figure
    fig = draw(list(run.results.values()), run.title, run.hnorms or None,
               settle_tol=settle_tol)
    fname = f"comparison.{fmt}"
    kw: dict[str, Any] = {"dpi": 130} if fmt == "png" else {"metadata": {"CreationDate": None}}
    od.figure(fname, fig, **kw)
    names.append(fname)
    for nm, r in run.runs.items():
        n = r.x0.shape[1]
        fname = f"runs_{nm}.csv"
        cols = [r.metrics[k] for k in RUN_METRICS]
        od.csv(fname, ["run"] + [f"x0_{i + 1}" for i in range(n)] + list(RUN_METRICS)
               + ["diverged"],
               np.column_stack([np.arange(r.runs), r.x0, *cols,
                                r.metrics["diverged"].astype(float)]),
               fmt=["%d"] + ["%.17g"] * n
               + [_RUN_FMT.get(k, "%.17g") for k in RUN_METRICS] + ["%d"])
        names.append(fname)
    if run.runs:
        from ..output.plotting import runs_figure

        fname = f"runs.{fmt}"
        od.figure(fname, runs_figure(list(run.runs.values()), run.title, settle_tol), **kw)
        names.append(fname)
    return names


def run_simulate(
    spec: Any,
    out_dir: str | Path | None,
    schemes=None,
    fmt: str = "png",
    fail_on_divergence: bool = False,
    intersample: int | None = None,
    t_final: float | None = None,
    explicit_vs_consistent: bool = False,
    allow_large: bool = False,
    overlay: bool = False,
    progress: Any = False,
    runs: int | None = None,
) -> SimulateRun:
    """Simulate ``spec`` and write the outputs to ``out_dir``.

    Parameters
    ----------
    spec : homdisc_cli.spec.models.Spec
        A loaded spec.
    out_dir : str or Path or None
        Output directory; nothing is written when None (or when the computation fails).
    schemes : list of str, optional
        Schemes to run (default: the spec's ``simulation.schemes``).
    fmt : str, optional
        Figure format, ``png`` or ``pdf``.
    fail_on_divergence : bool, optional
        A diverging scheme makes the exit code 1.
    intersample : int, optional
        Exact points recorded inside each sample.
    t_final : float, optional
        Horizon (overrides ``simulation.t_final``).
    explicit_vs_consistent : bool, optional
        Run the explicit and the consistent schemes first.
    allow_large : bool, optional
        Skip the resource estimate of :mod:`homdisc_cli.spec.budget` (``--allow-large``);
        otherwise a request over the limits raises BudgetError before any work.
    overlay : bool, optional
        comparison.png draws all schemes on shared axes instead of one column each.
    progress : bool or callable, optional
        A progress bar on a terminal, or a callback ``cb(done, total, desc)``.
    runs : int, optional
        Number of Monte Carlo runs (overrides ``simulation.runs``).

    Returns
    -------
    SimulateRun
        Unpacks as ``summary, exit_code``.

    Raises
    ------
    HomdiscError
        Bad input, or a design / scheme that cannot be built.
    """
    fmt = str(fmt).lower()
    if fmt not in FORMATS:
        raise SpecError(f"fmt: must be one of {', '.join(FORMATS)} (got {fmt!r})")
    od = (OutputDir(out_dir, command=COMMAND, inputs=spec_inputs(spec))
          if out_dir is not None else None)
    run = compute_simulate(spec, schemes=schemes, intersample=intersample, t_final=t_final,
                           explicit_vs_consistent=explicit_vs_consistent,
                           allow_large=allow_large, out_dir=out_dir, progress=progress,
                           runs=runs)
    run.fail_on_divergence = bool(fail_on_divergence)
    if od is not None:
        run.files = _stage(run, od, fmt, overlay) + ["summary.json"]
        run.summary["files"] = run.files
        od.json("summary.json", run.summary)
        od.commit()
    return run
