"""The ``certify`` command's logic, callable without the CLI (used by ``cli.certify`` and
``homdisc batch``). No typer here.

:func:`compute_certify` designs the controller of a loaded spec and computes the
certificate of Theorem 5 (:func:`homdisc_cli.certify.certify_design`; per
block, Corollary 4, for a multi-input spec). :func:`run_certify` then
writes, only after everything was computed (docs/outputs.md):

- ``certificate.json``: ``name``, ``h``, ``hhat``, ``r_star``, ``radius`` (which radius,
  whether it is a bound), ``radius_at_h``, ``F_nilpotency_residual``, ``k1: {holds,
  lambda_min_min, delta_at_min, ...}``, ``kstar: {found, margin, delta_points,
  sphere_points, k_max, per_k: [...]}``, ``verdict``, ``holds``, and the run parameters.
  Multi-input: ``multi_input: true``, ``holds``, ``verdict`` and one such certificate per
  block under ``blocks``.
- ``lambda_min.csv`` (header ``delta,lambda_min``) and ``lambda_min.png``;
- ``theta_worst.csv`` (header ``delta,k1,..,k<k_max>``: max over the sphere samples of
  ‖Θ_k(δ,v)v‖_d; empty field = diverged) and ``theta_worst.png``.
  Multi-input: the same files with a ``_block<i>`` suffix, one set per block.

Exit code: 0 the condition holds on the grid, 1 it does not (no k* ≤ k_max); a plant
outside Assumptions 1–2 or bad input raises :class:`~homdisc_cli.errors.HomdiscError`
(the CLI maps it to exit 2).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from . import multi
from .errors import HomdiscError
from .output import OutputDir
from .runs import CertifyRun

#: the command name under which the outputs are listed in the manifest
COMMAND = "certify"

__all__ = ["CertifyRun", "certify_options", "compute_certify", "run_certify", "progress_bar",
           "failure_hint"]


def certify_options(spec: Any, delta_points=None, sphere_points=None, k_max=None,
                    seed=None, delta_min_fraction=None) -> dict[str, Any]:
    """Grid sizes etc.: the spec's ``certify:`` section, overridden by the arguments that are
    not None.

    Parameters
    ----------
    spec : homdisc_cli.config.Spec
    delta_points, sphere_points, k_max, seed : int, optional
    delta_min_fraction : float, optional

    Returns
    -------
    dict
        ``delta_points``, ``sphere_points``, ``k_max``, ``seed``, ``delta_min_fraction``.
    """
    cs = spec.certify
    opts = {
        "delta_points": cs.delta_points,
        "sphere_points": cs.sphere_points,
        "k_max": cs.k_max,
        "seed": cs.seed,
        "delta_min_fraction": cs.delta_min_fraction,
    }
    for key, val in (("delta_points", delta_points), ("sphere_points", sphere_points),
                     ("k_max", k_max), ("seed", seed),
                     ("delta_min_fraction", delta_min_fraction)):
        if val is not None:
            opts[key] = val
    return opts


def progress_bar(enabled: bool = True):
    """A context manager yielding a ``progress(done, total)`` callback.

    Parameters
    ----------
    enabled : bool, optional
        A rich progress bar on stderr when True and stderr is a terminal, else a no-op
        (the callback is None).

    Returns
    -------
    contextlib.AbstractContextManager
    """
    import contextlib

    @contextlib.contextmanager
    def _noop():
        yield None

    if not enabled or not sys.stderr.isatty():
        return _noop()

    @contextlib.contextmanager
    def _bar():
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        with Progress(
            TextColumn("[bold]certify[/bold] {task.description}"),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeElapsedColumn(),
            console=Console(stderr=True),
            transient=True,
        ) as prog:
            task = prog.add_task("design, radii, Δ(δ)", total=None)

            def cb(done: int, total: int, desc: str | None = None) -> None:
                prog.update(task, completed=done, total=total,
                            description=desc or "Θ_k trajectories")

            yield cb

    return _bar()


def compute_certify(
    spec: Any,
    delta_points: int | None = None,
    sphere_points: int | None = None,
    k_max: int | None = None,
    seed: int | None = None,
    progress: bool | Callable[[int, int], None] | None = True,
    verified: dict[str, Any] | None = None,
    allow_large: bool = False,
    out_dir: str | Path | None = None,
) -> CertifyRun:
    """Design + certificate for a loaded spec (nothing is written).

    Parameters
    ----------
    spec : homdisc_cli.config.Spec
    delta_points, sphere_points, k_max, seed : int, optional
        Override the spec's ``certify:`` section.
    progress : bool or callable, optional
        A progress bar (True), none (False), or a ``progress(done, total)`` callback.
    verified : dict, optional
        The options of ``--verified`` (``homdisc_cli.verified.app.verified_options``).
    allow_large : bool, optional
        Skip the resource estimate (``--allow-large``).
    out_dir : str or Path, optional
        Where the files will go (for the output-size limit).

    Returns
    -------
    CertifyRun

    Raises
    ------
    HomdiscError
        Bad input, or a plant outside Assumptions 1–2; BudgetError (before any work) when
        the estimated cost exceeds the limits of :mod:`homdisc_cli.budget`.
    """
    from . import budget
    from .certify import certify_design

    if verified is not None:
        from .verified import require_flint

        require_flint()  # fail (exit 2) before the grid computation

    opts = certify_options(spec, delta_points, sphere_points, k_max, seed)
    est = budget.certify_estimate(spec, opts["delta_points"], opts["sphere_points"],
                                  opts["k_max"])
    budget.check(est, f"{budget.where(spec)}certify", out_dir, allow_large)
    t0 = time.perf_counter()
    cb_ctx = progress_bar(bool(progress)) if not callable(progress) else _given(progress)
    with cb_ctx as cb:
        if spec.is_multi:
            md = multi.design_blocks(**spec.multi_design_kwargs())
            nb = len(md.designs)

            def block_cb(i):
                if cb is None:
                    return None
                return lambda done, total: cb(i * total + done, nb * total,
                                              f"block {i + 1}/{nb}")

            certs = []
            for i, d in enumerate(md.designs):
                try:
                    certs.append(certify_design(d, h=None, progress=block_cb(i), **opts))
                except HomdiscError as exc:
                    raise type(exc)(f"block {i + 1}: {exc}") from exc
            for c in certs:
                c.set_sampling_period(spec.h)
            body = multi.mimo_certificate(md, certs)
            labels = [f"_block{i + 1}" for i in range(len(certs))]
            designs = list(md.designs)
        else:
            from .design import design_controller

            design = design_controller(**spec.design_kwargs())
            cert = certify_design(design, h=None, progress=cb, **opts)
            cert.set_sampling_period(spec.h)
            certs, labels = [cert], [""]
            body = cert.to_dict()
            designs = [design]
    certificate = {
        "name": spec.name,
        "h": spec.h,
        **body,
        "options": dict(opts),
    }
    run = CertifyRun(name=str(spec.name), summary=certificate, certs=certs, labels=labels,
                     options=opts)
    if verified is not None:
        from .verified.app import attach_verified

        cb_ctx = progress_bar(bool(progress)) if not callable(progress) else _given(progress)
        with cb_ctx as cb:
            run.verified = attach_verified(run, designs, verified, cb)
    run.wall_time_s = time.perf_counter() - t0
    return run


def _given(cb):
    import contextlib

    @contextlib.contextmanager
    def _ctx():
        yield cb

    return _ctx()


def stage_files(run: CertifyRun, od: OutputDir) -> list[str]:
    """Stage the output files of a computed run into ``od`` (nothing written yet).

    Parameters
    ----------
    run : CertifyRun
        A computed run.
    od : OutputDir
        Where the files are staged.

    Returns
    -------
    list of str
        The staged file names.
    """
    from .certify_plots import lambda_min_figure, theta_figure

    od.json("certificate.json", run.certificate)
    names = ["certificate.json"]
    for cert, lab in zip(run.certs, run.labels, strict=True):
        title = run.name + (f" (block {lab.split('block')[-1]})" if lab else "")
        od.csv(f"lambda_min{lab}.csv", "delta,lambda_min",
               np.column_stack([cert.deltas, cert.lambda_min]))
        header = ["delta"] + [f"k{k}" for k in range(1, cert.k_max + 1)]
        W = np.where(np.isfinite(cert.worst), cert.worst, np.nan).T
        od.text(f"theta_worst{lab}.csv", _csv_with_blanks(header, cert.deltas, W))
        od.figure(f"lambda_min{lab}.png", lambda_min_figure(cert, title), dpi=120)
        od.figure(f"theta_worst{lab}.png", theta_figure(cert, title), dpi=120)
        names += [f"lambda_min{lab}.csv", f"theta_worst{lab}.csv", f"lambda_min{lab}.png",
                  f"theta_worst{lab}.png"]
    if run.verified is not None:
        from .verified.plots import cover_figure

        for rep, cert, lab in zip(run.verified, run.certs, run.labels, strict=True):
            title = run.name + (f" (block {lab.split('block')[-1]})" if lab else "")
            od.figure(f"verified_cover{lab}.png",
                      cover_figure(rep, cert, f"{title}: proof of k* = 1 over (0, R]"),
                      dpi=120)
            names.append(f"verified_cover{lab}.png")
    return names


def _csv_with_blanks(header, deltas, W) -> str:
    lines = [",".join(header)]
    for d, row in zip(deltas, W, strict=True):
        cells = [repr(float(d))] + ["" if not np.isfinite(v) else repr(float(v)) for v in row]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def run_certify(
    spec: Any,
    out_dir: str | Path | None,
    delta_points: int | None = None,
    sphere_points: int | None = None,
    k_max: int | None = None,
    progress: bool | Callable[[int, int], None] | None = True,
    seed: int | None = None,
    verified: dict[str, Any] | None = None,
    allow_large: bool = False,
) -> CertifyRun:
    """Certify ``spec`` and write the files above into ``out_dir``.

    Parameters
    ----------
    spec : homdisc_cli.config.Spec
        A loaded spec.
    out_dir : str or Path or None
        Output directory; nothing is written when None (or when the computation fails).
    delta_points, sphere_points, k_max, seed : int, optional
        Override the spec's ``certify:`` section.
    progress : bool or callable, optional
        A progress bar on a terminal (True), none (False), or a ``progress(done, total)``
        callback.
    verified : dict, optional
        The options of ``--verified`` (``homdisc_cli.verified.app.verified_options``):
        also prove the k* = 1 condition by ball arithmetic.
    allow_large : bool, optional
        Skip the resource estimate of :mod:`homdisc_cli.budget` (``--allow-large``);
        otherwise a request over the limits raises BudgetError before any work.

    Returns
    -------
    CertifyRun
        ``exit_code`` 0: the condition of the consistency theorem (Theorem 5) holds on the
        grid, 1: it does not (with ``verified``: 0 only when the condition is proven).
        Unpacks as ``certificate, exit_code``.

    Raises
    ------
    HomdiscError
        Bad input, or a plant outside Assumptions 1–2, or python-flint missing with
        ``verified`` (the CLI maps it to exit 2).
    """
    od = OutputDir(out_dir, command=COMMAND) if out_dir is not None else None
    run = compute_certify(spec, delta_points, sphere_points, k_max, seed, progress,
                          verified=verified, allow_large=allow_large, out_dir=out_dir)
    if od is not None:
        run.files = stage_files(run, od)
        od.commit()
    return run



def failure_hint(cert: dict[str, Any], spec_path: str = "SPEC") -> str:
    """What to try next when a certificate does not hold (one line, with the numbers that
    motivate it): ``homdisc tune``, a μ closer to 0, a larger k_max.

    Parameters
    ----------
    cert : dict
        A certificate dict (``certificate.json``; single or multi-input).
    spec_path : str, optional
        The spec file, named in the suggested ``homdisc tune`` command.

    Returns
    -------
    str
        The hint ("" when the certificate holds).
    """
    parts = cert.get("blocks") if cert.get("multi_input") else [cert]
    bad = [(i, p) for i, p in enumerate(parts, start=1) if not p.get("holds")]
    if not bad:
        return ""
    i, p = bad[0]
    where = f"block {i}: " if len(parts) > 1 else ""
    per_k = p["kstar"]["per_k"]
    k_max = p["kstar"]["k_max"]
    vals = [(e["k"], e["worst"]) for e in per_k if e["worst"] is not None]
    tips = []
    if vals:
        kb, wb = min(vals, key=lambda kv: kv[1])
        tips.append(f"{where}smallest max‖Θ_k v‖_d is {wb:.4g} at k = {kb} (needs < 1)")
        tail = [w for k, w in vals if k > k_max - 3]
        if len(tail) >= 2 and tail[-1] < tail[0] and kb >= k_max - 1:
            slope = (tail[0] - tail[-1]) / (len(tail) - 1)
            need = int(math.ceil((tail[-1] - 1.0) / slope)) + 1 if tail[-1] >= 1 else 1
            tips.append(f"the worst value still decreases at k_max = {k_max} (by about "
                        f"{slope:.3g} per step): try --k-max {k_max + max(need, 5)}")
    mu = p.get("mu")
    if isinstance(mu, (int, float)) and mu != 0:
        mu2 = mu / 2
        tips.append(f"a mu closer to 0 is easier to certify (e.g. mu: {mu2:.3g})")
        rng = sorted([mu, mu / 10])
        tips.append(f"or let `homdisc tune {spec_path}` search the design family of the LMI (10) "
                    f"(add `tune: {{mu: [{rng[0]:.3g}, {rng[1]:.3g}]}}` to move mu too)")
    return "; ".join(tips)
