"""Figures of a parameter sweep: every reported metric against each swept parameter
(``sweep_<param>.png`` in the batch output), one line per combination of the other
swept parameters. Matplotlib (Agg), no pyplot state."""

from __future__ import annotations

import math
import re
from typing import Any

__all__ = ["sweep_figures", "sweep_metrics"]

_METRICS = (
    ("k_star", "k* found (certify)"),
    ("kstar_worst", "worst ‖Θ_k* v‖_d (certify, < 1 wanted)"),
    ("kstar_margin", "normalized margin (certify, > 0 wanted)"),
    ("r_star", "r* (certify)"),
    ("lmi_residual", "LMI residual (design)"),
)


_MARKERS = ("o", "s", "^", "D", "v", "P", "X")
_STYLES = ("-", "--", ":", "-.")


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def sweep_metrics(rows: list[dict[str, Any]]) -> list[tuple[str, str]]:
    """(key, label) of the metrics with at least one number in ``rows``; the per-scheme
    settling times appear as ``settling_time[<scheme>]``.

    Parameters
    ----------
    rows : list of dict
        The report rows of the batch (one per case, the swept parameters and the metrics).
    """
    out = [(k, lab) for k, lab in _METRICS if any(_num(r.get(k)) is not None for r in rows)]
    schemes: list[str] = []
    for r in rows:
        for s in (r.get("settling_time") or {}):
            if s not in schemes:
                schemes.append(s)
    for s in schemes:
        out.append((f"settling_time[{s}]", f"settling time of {s} (s; none = did not settle)"))
    return out


def _value(row: dict[str, Any], key: str) -> float | None:
    m = re.fullmatch(r"settling_time\[(.+)\]", key)
    if m:
        return _num((row.get("settling_time") or {}).get(m.group(1)))
    return _num(row.get(key))


def sweep_figures(rows: list[dict[str, Any]]) -> list[tuple[str, Any]]:
    """[(file name, Figure)] for every swept parameter with numeric values (no figure when
    nothing was swept).

    Parameters
    ----------
    rows : list of dict
        The report rows of the batch (one per case, the swept parameters and the metrics).
    """
    from matplotlib.figure import Figure

    rows = [r for r in rows if r.get("params")]
    if not rows:
        return []
    params: list[str] = []
    for r in rows:
        for p in r["params"]:
            if p not in params and _num(r["params"][p]) is not None:
                params.append(p)
    metrics = sweep_metrics(rows)
    if not metrics:
        return []
    figs = []
    for p in params:
        others = [q for q in params if q != p]
        groups: dict[tuple, list[dict[str, Any]]] = {}
        for r in rows:
            if _num(r["params"].get(p)) is None:
                continue
            key = tuple((q, r["params"].get(q)) for q in others)
            groups.setdefault(key, []).append(r)
        ncol = min(3, len(metrics))
        nrow = -(-len(metrics) // ncol)
        fig = Figure(figsize=(4.4 * ncol + 1.8, 3.2 * nrow + 0.6), layout="constrained")
        axes = fig.subplots(nrow, ncol, squeeze=False)
        for ax, (key, label) in zip(axes.flat, metrics, strict=False):
            for gi, (gkey, grp) in enumerate(groups.items()):
                grp = sorted(grp, key=lambda r: float(r["params"][p]))
                xs = [float(r["params"][p]) for r in grp]
                ys = [_value(r, key) for r in grp]
                ys = [math.nan if y is None else y for y in ys]
                name = ", ".join(f"{q} = {v}" for q, v in gkey) or "all cases"
                # lines that coincide stay visible: open markers of decreasing size and a
                # line style per group, drawn from the largest marker down
                ax.plot(xs, ys, ls=_STYLES[gi % len(_STYLES)],
                        marker=_MARKERS[gi % len(_MARKERS)], mfc="none",
                        ms=max(3.0, 8.0 - 1.2 * gi), lw=1.0, label=name, zorder=2 + gi)
                bad = [(x, y) for x, y, r in zip(xs, ys, grp, strict=True)
                       if r.get("status") != "ok"]
                for x, y in bad:  # at its value when it has one, else on the bottom edge
                    if math.isnan(y):
                        ax.plot([x], [0.0], "x", color="tab:red", ms=7, clip_on=False,
                                transform=ax.get_xaxis_transform(), zorder=10)
                    else:
                        ax.plot([x], [y], "x", color="tab:red", ms=7, zorder=10)
            if all(_value(r, key) is None for g in groups.values() for r in g):
                ax.text(0.5, 0.5, "no value in any case\n(e.g. never settled)",
                        transform=ax.transAxes, ha="center", va="center", fontsize=9)
            ax.set_title(label, fontsize=9)
            ax.set_xlabel(p)
            ax.grid(alpha=0.3)
            if key == "lmi_residual" and any((_value(r, key) or 0) > 0 for r in rows):
                ax.set_yscale("log")
        for ax in list(axes.flat)[len(metrics):]:
            ax.set_visible(False)
        handles, labels = axes.flat[0].get_legend_handles_labels()
        if len(groups) > 1:
            fig.legend(handles, labels, loc="outside right upper", fontsize=8, frameon=False)
        fig.suptitle(f"sweep over {p}: each metric against {p}"
                     + (f" (one line per {', '.join(others)})" if others and len(groups) > 1
                        else "")
                     + "; red x: case failed or errored (on the bottom edge when it has no "
                     "value)",
                     fontsize=10)
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", p)
        figs.append((f"sweep_{safe}.png", fig))
    return figs
