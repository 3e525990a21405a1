"""Plot of the proof's cover of (0, R]: δ-intervals coloured proven / failed / open, above
it the grid values λ_min(Δ(δ))/δ of the float certificate and the proven margin."""

from __future__ import annotations

import numpy as np

COLOURS = {"proven": "tab:green", "failed": "tab:red", "open": "0.75"}


def cover_figure(report, cert, title: str = ""):
    """Figure: top, λ_min(Δ(δ))/δ on the float grid (markers) and the proven margin
    (dashed); bottom, the proof's cover of [0, R].

    Parameters
    ----------
    report : VerifiedReport
        The proof's report.
    cert : Certificate
        The float certificate (its grid).
    title : str, optional
        Figure title.
    """
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    fig = Figure(figsize=(7.5, 4.2))
    ax, bx = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    d = np.asarray(cert.deltas)
    ratio = np.asarray(cert.lambda_min) / d
    ax.plot(d, ratio, ".", ms=3, color="tab:blue", label="grid: λ_min(Δ(δ))/δ (float)")
    ax.axhline(0.0, color="k", lw=0.6)
    if report.margin is not None and report.margin > 0:
        ax.axhline(report.margin, color="tab:green", ls="--", lw=1,
                   label=f"proven lower bound {report.margin:.3g} (proven δ)")
    ax.set_ylabel("λ_min(Δ(δ))/δ")
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or "proof of the k* = 1 condition over (0, R]", fontsize=9)
    R = report.covered.get("R") or float(d[-1])
    for lo, hi, st in report.pieces:
        bx.axvspan(lo, hi, color=COLOURS[st], lw=0)
    bx.set_yticks([])
    bx.set_xlim(0.0, R)
    bx.set_xlabel("δ (sampling step δĥ)")
    bx.legend(handles=[Patch(color=c, label=s) for s, c in COLOURS.items()], ncol=3,
              fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.55), frameon=False)
    fig.subplots_adjust(bottom=0.22, hspace=0.08)
    return fig
