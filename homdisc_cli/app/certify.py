"""The ``certify`` command's logic, callable without the CLI (used by ``cli.certify`` and
``homdisc batch``). No typer here.

:func:`compute_certify` designs the controller of a loaded spec and computes the
certificate of Theorem 5 (:func:`homdisc_cli.certificate.certify_design`; per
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

import copy
import math
import time
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..certificate import multi
from ..core.homogeneity import delta_of_hnorm, hnorm_of_delta
from ..errors import HomdiscError
from ..output.outdir import OutputDir, spec_inputs
from ..output.provenance import content_hash, run_metadata
from .design import design_of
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
    spec : homdisc_cli.spec.models.Spec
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
    from ..output.progress import progress_bar as bar

    return bar(enabled, "certify")


#: certificates kept per process, by the content hash of (design, grid options): the
#: certificate does not depend on h, so the cases of a sweep over h (or repeated specs)
#: compute it once per worker process
CERT_CACHE_SIZE = 16
_CERT_CACHE: OrderedDict[str, Any] = OrderedDict()


def design_hash(design: Any, opts: dict[str, Any]) -> str:
    """sha256 of what a certificate depends on: A, B, μ, ρ, the LMI solution X, Y and the
    grid options (not h).

    Parameters
    ----------
    design : Design
    opts : dict
        The grid options (:func:`certify_options`).

    Returns
    -------
    str
        Hex digest.
    """
    return content_hash({"A": np.asarray(design.A, dtype=float),
                         "B": np.asarray(design.B, dtype=float),
                         "X": np.asarray(design.X, dtype=float),
                         "Y": np.asarray(design.Y, dtype=float),
                         "mu": float(design.mu), "rho": float(design.rho), "opts": dict(opts)})


def _certify_cached(design: Any, progress: Any, opts: dict[str, Any]) -> tuple[Any, str, bool]:
    """(certificate, design hash, reused): :func:`certify_design` once per content hash."""
    from ..certificate import certify_design

    key = design_hash(design, opts)
    hit = _CERT_CACHE.get(key)
    if hit is not None:
        _CERT_CACHE.move_to_end(key)
        return copy.deepcopy(hit), key, True
    cert = certify_design(design, h=None, progress=progress, **opts)
    _CERT_CACHE[key] = copy.deepcopy(cert)
    while len(_CERT_CACHE) > CERT_CACHE_SIZE:
        _CERT_CACHE.popitem(last=False)
    return cert, key, False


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
    spec : homdisc_cli.spec.models.Spec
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
        the estimated cost exceeds the limits of :mod:`homdisc_cli.spec.budget`.
    """
    from ..spec import budget

    if verified is not None:
        from ..verified import require_flint

        require_flint()  # fail (exit 2) before the grid computation

    opts = certify_options(spec, delta_points, sphere_points, k_max, seed)
    est = budget.certify_estimate(spec, opts["delta_points"], opts["sphere_points"],
                                  opts["k_max"])
    budget.check(est, f"{budget.where(spec)}certify", out_dir, allow_large)
    t0 = time.perf_counter()
    cb_ctx = progress_bar(bool(progress)) if not callable(progress) else _given(progress)
    with cb_ctx as cb:
        if spec.is_multi:
            md = design_of(spec)
            nb = len(md.designs)

            def block_cb(i):
                if cb is None:
                    return None
                return lambda done, total: cb(i * total + done, nb * total,
                                              f"block {i + 1}/{nb}")

            certs, hashes, reused = [], [], []
            for i, d in enumerate(md.designs):
                try:
                    c, key, hit = _certify_cached(d, block_cb(i), opts)
                except HomdiscError as exc:
                    raise type(exc)(f"block {i + 1}: {exc}") from exc
                certs.append(c)
                hashes.append(key)
                reused.append(hit)
            for c in certs:
                c.set_sampling_period(spec.h)
            body = multi.mimo_certificate(md, certs)
            labels = [f"_block{i + 1}" for i in range(len(certs))]
            designs = list(md.designs)
            x0s = _block_x0(spec, md)
            for blk, c, d, z in zip(body["blocks"], certs, md.designs, x0s, strict=True):
                blk["at_h"] = sampling_period_view(c, spec.h, d, z)
            body["all_h"] = all_h_statement(body["holds"], certs[0].mu, spec.h)
            dsg: Any = md
        else:
            design = design_of(spec)
            if not design.nilpotent and design.m == 1:
                run = _compute_general(spec, design, opts, cb, verified)
                run.wall_time_s = time.perf_counter() - t0
                return run
            cert, key, hit = _certify_cached(design, cb, opts)
            hashes, reused = [key], [hit]
            cert.set_sampling_period(spec.h)
            certs, labels = [cert], [""]
            body = cert.to_dict()
            designs = [design]
            x0 = spec.x0_array() if spec.simulation is not None else None
            body["at_h"] = sampling_period_view(cert, spec.h, design, x0)
            body["all_h"] = all_h_statement(cert.holds, cert.mu, spec.h)
            dsg = design
    certificate = {
        "name": spec.name,
        "h": spec.h,
        **body,
        "options": dict(opts),
        # the content hash of (design, grid); reused: computed earlier in this process for
        # the same hash (a sweep over h: the certificate does not depend on h)
        "design_hash": hashes[0] if len(hashes) == 1 else hashes,
        "certificate_reused": all(reused),
        **run_metadata(spec, dsg),
    }
    run = CertifyRun(name=str(spec.name), summary=certificate, certs=certs, labels=labels,
                     options=opts)
    if verified is not None:
        from ..verified.app import attach_verified

        cb_ctx = progress_bar(bool(progress)) if not callable(progress) else _given(progress)
        with cb_ctx as cb:
            run.verified = attach_verified(run, designs, verified, cb)
        if run.certificate.get("proven") and run.certificate.get("all_h", {}).get("holds"):
            run.certificate["all_h"] = all_h_statement(True, certs[0].mu, spec.h, proven=True)
    run.wall_time_s = time.perf_counter() - t0
    return run


def _compute_general(spec: Any, design: Any, opts: dict[str, Any], cb, verified) -> CertifyRun:
    """The certificate of a plant whose A is not nilpotent (:mod:`.certify.general`): at the
    spec's h, on ``certify.radius_range`` (δ grid size reused as the number of radii)."""
    from ..certificate.general import certify_general

    if verified is not None:
        raise HomdiscError("certify --verified: the ball-arithmetic proof covers integrator "
                           "chains (A nilpotent) only; run certify without --verified")
    x0 = spec.x0_array() if spec.simulation is not None else None
    rr = spec.certify.radius_range
    cert = certify_general(design, spec.h, radius_range=None if rr is None else tuple(rr),
                           x0=x0, radius_points=opts["delta_points"],
                           sphere_points=opts["sphere_points"], k_max=opts["k_max"],
                           seed=opts["seed"], progress=cb)
    body = cert.to_dict()
    body["all_h"] = {"holds": False, "statement": (
        f"A is not nilpotent: the sampled plant is not homogeneous, so this certificate holds "
        f"at h = {spec.h:g} only (Lemma 1 of the paper does not carry over); certify again "
        "for another sampling period.")}
    certificate = {"name": spec.name, **body, "options": dict(opts),
                   **run_metadata(spec, design)}
    return CertifyRun(name=str(spec.name), summary=certificate, certs=[cert], labels=[""],
                      options=opts)


def _block_x0(spec: Any, md: Any) -> list:
    """x0 of every block (block coordinates), or Nones without a simulation section."""
    if spec.simulation is None:
        return [None] * len(md.designs)
    x0 = spec.x0_array()[None, :]
    z = x0 if md.transform is None else md.transform.to_z(x0)
    return [z[0, s] for s in md.slices]


def all_h_statement(holds: bool, mu: float, h: float, proven: bool = False) -> dict[str, Any]:
    """What the certificate says about every sampling period (homogeneity module);
    ``proven``: the condition is proven for every δ of (0, R] (``--verified``), not only
    sampled on the grid."""
    what = "finite-time" if mu < 0 else "nearly fixed-time"
    if holds:
        basis = ("the proof covers every δ ∈ (0, R] of steps δĥ, so all of them at once "
                 "(proven in ball arithmetic: the verified section)" if proven else
                 "the grid δ ∈ (0, r*] of steps δĥ covers all of them at once")
        tail = "" if proven else " (evidence on a grid, not a proof)"
        text = (
            f"The design is a consistent discretization for EVERY sampling period h > 0, not "
            f"only for h = {h:g}: by homogeneity (Lemma 1 of the paper) a state with ‖x‖_d = r "
            "sampled with period h behaves exactly like a state with ‖x‖_d = 1 sampled with "
            f"h·r^μ, and {basis}. Changing h changes the time scale, not the {what} "
            f"stability{tail}."
        )
    else:
        text = (
            "No k* was found, and by homogeneity (Lemma 1 of the paper) this does not depend on "
            f"h: the same failing points occur for every sampling period (at h = {h:g} they are "
            "the states with the ‖x‖_d given by at_h)."
        )
    return {"holds": bool(holds), "statement": text}


def sampling_period_view(cert: Any, h: float, design: Any, x0=None) -> dict[str, Any]:
    """The certificate read at the spec's h: the grid point δ (step δĥ from a unit
    state) stands for the states with ‖x‖_d = (δĥ/h)^{1/μ} sampled with period h."""
    mu, hhat = float(cert.mu), float(cert.hhat)
    d = np.asarray(cert.deltas, dtype=float)
    r = hnorm_of_delta(d[[0, -1]], mu, hhat, h)
    lo, hi = float(min(r)), float(max(r))
    out: dict[str, Any] = {
        "h": float(h),
        "relation": "delta * hhat = h * ‖x‖_d^mu, i.e. ‖x‖_d = (delta * hhat / h)^(1/mu)",
        "hnorm_min": lo,
        "hnorm_max": hi,
        "meaning": (
            f"at h = {h:g} the δ grid stands for the states with {lo:.4g} ≤ ‖x‖_d ≤ {hi:.4g}"
            + (" (larger δ = smaller states; below the smallest, the radius at h applies: "
               "from there x_k = 0 after n samples)" if mu < 0 else
               " (larger δ = larger states; the largest is the radius at h: every trajectory "
               "is inside it after n samples)")
        ),
    }
    if x0 is not None:
        with np.errstate(over="ignore"):
            r0 = float(design.dil.norm(np.asarray(x0, dtype=float)))
        dx = delta_of_hnorm(r0, mu, hhat, h) if r0 > 0 else None
        out["x0_hnorm"] = r0
        out["x0_delta"] = dx
        out["x0_on_grid"] = bool(dx is not None and d[0] <= dx <= d[-1])
    return out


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
    from ..output.certify_plots import lambda_min_figure, theta_figure

    od.json("certificate.json", run.certificate)
    names = ["certificate.json"]
    if run.certificate.get("plant") == "general":
        from ..output.certify_plots import ratio_figure

        cert = run.certs[0]
        header = ["r"] + [f"k{k}" for k in range(1, cert.k_max + 1)]
        W = np.where(np.isfinite(cert.worst), cert.worst, np.nan).T
        od.text("kstar_ratio.csv", _csv_with_blanks(header, cert.radii, W))
        od.figure("kstar_ratio.png", ratio_figure(cert, run.name), dpi=120)
        return names + ["kstar_ratio.csv", "kstar_ratio.png"]
    for cert, lab in zip(run.certs, run.labels, strict=True):
        title = run.name + (f" (block {lab.split('block')[-1]})" if lab else "")
        od.csv(f"lambda_min{lab}.csv", "delta,lambda_min",
               np.column_stack([cert.deltas, cert.lambda_min]))
        header = ["delta"] + [f"k{k}" for k in range(1, cert.k_max + 1)]
        W = np.where(np.isfinite(cert.worst), cert.worst, np.nan).T
        od.text(f"theta_worst{lab}.csv", _csv_with_blanks(header, cert.deltas, W))
        at_h = _part(run.certificate, lab).get("at_h") or {}
        h, xd = at_h.get("h"), at_h.get("x0_delta")
        od.figure(f"lambda_min{lab}.png", lambda_min_figure(cert, title, h, xd), dpi=120)
        od.figure(f"theta_worst{lab}.png", theta_figure(cert, title, h, xd), dpi=120)
        names += [f"lambda_min{lab}.csv", f"theta_worst{lab}.csv", f"lambda_min{lab}.png",
                  f"theta_worst{lab}.png"]
    if run.verified is not None:
        from ..verified.plots import cover_figure

        for rep, cert, lab in zip(run.verified, run.certs, run.labels, strict=True):
            title = run.name + (f" (block {lab.split('block')[-1]})" if lab else "")
            od.figure(f"verified_cover{lab}.png",
                      cover_figure(rep, cert, f"{title}: proof of k* = 1 over (0, R]"),
                      dpi=120)
            names.append(f"verified_cover{lab}.png")
    return names


def _part(certificate: dict[str, Any], label: str) -> dict[str, Any]:
    """The certificate dict of one block ("_block<i>") or of the whole single-input spec."""
    if not label:
        return certificate
    return certificate["blocks"][int(label.split("block")[-1]) - 1]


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
    spec : homdisc_cli.spec.models.Spec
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
        Skip the resource estimate of :mod:`homdisc_cli.spec.budget` (``--allow-large``);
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
    od = (OutputDir(out_dir, command=COMMAND, inputs=spec_inputs(spec))
          if out_dir is not None else None)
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
