"""``certify --verified``: attach the proof to a computed certify run (no typer; the files
are staged by :func:`homdisc_cli.app.certify.stage_files`).

The ``verified`` section of certificate.json (one per block under ``blocks`` for a
multi-input spec, and a combined one at the top) has the keys ``method, statement,
covered, boxes, precision, margin, wall_s, verdict`` and diagnostics. The top-level
``verdict`` starts with "proven" only when every part (every block) is proven; otherwise
it starts with "holds on the grid; proof covers …" (or, when the grid check also
fails, "does not hold on the grid; proof covers …").
"""

from __future__ import annotations

from typing import Any

from . import DEFAULTS, REFINE_FACTOR, VerifiedReport, require_flint, verify_design


def verified_options(precision=None, time_budget=None, max_boxes=None,
                     refine_margin=None, workers=None) -> dict[str, Any]:
    """The options of ``--verified``: :data:`DEFAULTS` with the given ones.

    Parameters
    ----------
    precision : int, optional
        Bits (default from DEFAULTS).
    time_budget : float, optional
        Seconds.
    max_boxes : int, optional
        Most boxes.
    refine_margin : bool, optional
        Sharpen the proven margin once decided.
    workers : int, optional
        Processes for the k > 1 boxes (0: one per CPU).
    """
    out = dict(DEFAULTS)
    for k, v in (("precision", precision), ("time_budget", time_budget),
                 ("max_boxes", max_boxes), ("refine_margin", refine_margin),
                 ("workers", workers)):
        if v is not None:
            out[k] = v
    return out


def attach_verified(run, designs: list, options: dict[str, Any], progress=None) -> list:
    """Run :func:`verify_design` for every design of ``run`` (one per block), write the
    ``verified`` sections and the top-level verdict into ``run.certificate``. The time
    budget is shared equally by the blocks. Returns the reports.

    Parameters
    ----------
    run : CertifyRun
        The certify stage's run (its certificate gains the sections).
    designs : list of Design
        One per block.
    options : dict
        The options of :func:`verified_options`.
    progress : callable, optional
        Progress callback of :func:`verify_design`.
    """
    require_flint()
    nb = len(designs)
    reports: list[VerifiedReport] = []
    for i, (d, cert) in enumerate(zip(designs, run.certs, strict=True)):
        cb = kcb = None
        if progress is not None:
            who = f"proof{f' block {i + 1}/{nb}' if nb > 1 else ''}"

            def cb(done, total, i=i, who=who):
                progress(int(1000 * (i + done / total)), 1000 * nb,
                         f"{who}: {done / total:.0%} of (0, R] settled")

            def kcb(k, evaluated, decided, still_open, who=who):
                # the bar shows the share of the current boxes that is decided
                progress(decided, max(1, decided + still_open),
                         f"{who}: k = {k}, {decided} boxes decided, {still_open} open "
                         f"({evaluated} evaluated)")
        rep = verify_design(d, cert.radius.value, cert.r_star,
                            precision=options["precision"],
                            time_budget=float(options["time_budget"]) / nb,
                            max_boxes=int(options["max_boxes"]),
                            refine=REFINE_FACTOR if options.get("refine_margin") else 0.0,
                            progress=cb, k_max=int(getattr(cert, "k_max", 1) or 1),
                            k_grid=getattr(cert, "kstar", None), kstar_progress=kcb,
                            workers=int(options.get("workers", 0)))
        reports.append(rep)
    c = run.certificate
    if nb == 1:
        c["verified"] = reports[0].to_dict()
    else:
        for b, rep in zip(c["blocks"], reports, strict=True):
            b["verified"] = rep.to_dict()
        c["verified"] = combined(reports)
    c["verified"]["options"] = dict(options)
    all_proven = all(r.proven for r in reports)
    text = "; ".join((f"block {i + 1}: " if nb > 1 else "") + r.summary()
                     for i, r in enumerate(reports))
    c["verdict_grid"] = c.get("verdict", "")
    if all_proven:
        c["verdict"] = f"proven: {text}."
    else:
        head = "holds on the grid" if c.get("holds") else "does not hold on the grid"
        c["verdict"] = f"{head}; {text}."
    c["proven"] = all_proven
    return reports


def combined(reports: list[VerifiedReport]) -> dict:
    """The ``verified`` section of a multi-input certificate from the blocks' reports.

    Parameters
    ----------
    reports : list of VerifiedReport
        One per block.
    """
    return {
        "method": reports[0].method,
        "statement": " | ".join(f"block {i + 1}: {r.statement}" for i, r in enumerate(reports)),
        "covered": [r.covered for r in reports],
        "boxes": sum(r.boxes for r in reports),
        "precision": reports[0].precision,
        "margin": min((r.margin for r in reports if r.margin is not None), default=None),
        "wall_s": sum(r.wall_s for r in reports),
        "verdict": "proven" if all(r.proven for r in reports) else "not proven",
        "kstar": [r.kstar for r in reports],
    }
