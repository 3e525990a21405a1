"""Figures of ``homdisc simulate`` (matplotlib, Agg; no pyplot global state).

:func:`comparison_figure` draws the paper's layout (Figs. 2 and
3): one column per scheme, the states on top, the control below,
and a log-scale row with ‖x_k‖₂ (and ‖x‖_d when given), where the exact zero of
the consistent scheme and the chattering of the explicit one are visible. A run
that diverged is marked (red line and label) at the time it was stopped.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.figure import Figure  # a bare Figure renders with Agg; pyplot is not used

from ..core import constants as _C
from ..core.linalg import norm2
from ..core.text import num
from ..registry import SCHEME_TITLES

__all__ = ["comparison_figure", "overlay_figure", "runs_figure", "SCHEME_TITLES", "TIME_LABEL"]

TIME_LABEL = "time t (s)"


_DIVERGED = "tab:red"
_SETTLED = "tab:green"


def comparison_figure(
    results: Sequence,
    title: str | None = None,
    hnorms: Mapping[str, np.ndarray] | None = None,
    settle_tol: float = _C.SETTLE_TOL,
) -> Figure:
    """Figure with one column per
    :class:`~homdisc_cli.simulation.simulate.SimResult` in ``results``.

    Rows: states x_i(t) (exact inter-sample points when the result has them), the control
    u(t) (held on each sample interval: a staircase), and ‖x_k‖₂ on a log scale, with
    ‖x_k‖_d dashed when ``hnorms[name]`` (values at the samples) is given. Samples where
    the state is exactly 0 cannot be drawn on a log axis; the settling time marks them.

    Parameters
    ----------
    results : sequence of SimResult
        One column each.
    title : str, optional
        Figure title.
    hnorms : mapping, optional
        ``{scheme name: ‖x_k‖_d}`` at the samples.
    settle_tol : float, optional
        The settling threshold drawn on the norm panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ncol = max(1, len(results))
    fig = Figure(figsize=(4.2 * ncol + 0.6, 8.2), layout="constrained")
    axes = fig.subplots(3, ncol, squeeze=False, sharex="col")
    any_div = any(r.diverged for r in results)
    # share y across columns when comparable (a diverged column would flatten the others)
    if not any_div and ncol > 1:
        for row in range(2):
            for c in range(1, ncol):
                axes[row, c].sharey(axes[row, 0])
    for c, r in enumerate(results):
        _column(axes[:, c], r, None if hnorms is None else hnorms.get(r.name), settle_tol,
                legend=c == ncol - 1)
    if title:
        fig.suptitle(title)
    return fig


#: |values| above this are not drawn on the linear state / control axes (matplotlib's axis
#: limits, margins and transforms overflow near the float maximum)
PLOT_MAX = _C.PLOT_MAX
#: the norm axis reaches down at most to this fraction of the settling tolerance
NORM_AXIS_DECADES = 1e-6


def _drawable(v):
    """``v`` with non-finite values and values beyond ±:data:`PLOT_MAX` as NaN, and
    whether any were dropped."""
    v = np.asarray(v, dtype=float)
    with np.errstate(invalid="ignore"):
        bad = ~(np.abs(v) <= PLOT_MAX)
    clipped = bool(np.any(bad & np.isfinite(v)))
    return (np.where(bad, np.nan, v) if bad.any() else v), clipped


_LINESTYLES = ("-", "--", ":", "-.")


def overlay_figure(
    results: Sequence,
    title: str | None = None,
    hnorms: Mapping[str, np.ndarray] | None = None,
    settle_tol: float = _C.SETTLE_TOL,
) -> Figure:
    """All schemes on shared axes (``--overlay``): one colour per scheme, one line style
    per state / input component. Rows: states, control (staircase), ‖x_k‖₂ (log) with the
    settling times and divergences marked.

    Parameters
    ----------
    results : sequence of SimResult
        The schemes to draw.
    title : str, optional
        Figure title.
    hnorms : mapping, optional
        ``{scheme name: ‖x_k‖_d}`` (accepted for the same call as the column figure).
    settle_tol : float, optional
        The settling threshold drawn on the norm panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig = Figure(figsize=(10.0, 8.2), layout="constrained")
    ax = fig.subplots(3, 1, sharex=True)
    colors = [f"C{i}" for i in range(10)]
    for idx, r in enumerate(results):
        col = colors[idx % len(colors)]
        label = SCHEME_TITLES.get(r.name, r.name)
        ts, xs = (r.t_dense, r.x_dense) if r.t_dense is not None else (r.t, r.x)
        with np.errstate(invalid="ignore", over="ignore"):
            for i in range(xs.shape[1]):
                ax[0].plot(ts, xs[:, i], color=col, lw=1.0,
                           ls=_LINESTYLES[i % len(_LINESTYLES)],
                           label=f"{r.name}: x{i + 1}")
            k = min(len(r.u), len(r.t))
            if k:
                te = np.append(r.t[:k], r.t[k] if k < len(r.t) else r.t[k - 1] + r.h)
                for j in range(r.u.shape[1]):
                    uu = np.append(r.u[:k, j], r.u[k - 1, j])
                    ax[1].step(te, uu, where="post", color=col, lw=1.0,
                               ls=_LINESTYLES[j % len(_LINESTYLES)],
                               label=f"{r.name}: u{j + 1}" if r.u.shape[1] > 1 else r.name)
            nr = norm2(r.x, axis=1)
        ax[2].semilogy(r.t, np.where(nr > 0, nr, np.nan), color=col, lw=1.0, label=label)
        met = r.metrics
        if met.get("settling_time") is not None:
            ax[2].axvline(met["settling_time"], color=col, lw=0.8, ls="--")
        if met.get("diverged"):
            td = met.get("diverged_at")
            ax[2].axvline(float(r.t[-1]) if td is None else td, color=_DIVERGED, lw=1.2)
    with np.errstate(over="ignore", invalid="ignore"):
        all_norms = np.concatenate([norm2(r.x, axis=1) for r in results]) if results else []
    _norm_limits(ax[2], np.where(np.asarray(all_norms) <= PLOT_MAX, all_norms, np.nan),
                 settle_tol, True)
    ax[2].axhline(settle_tol, color="0.5", lw=0.7, ls=":", label=f"tol {settle_tol:.0e}")
    calm = [r for r in results if not r.diverged]
    if calm and len(calm) < len(results):  # a diverged scheme would flatten the others
        for a, get in ((ax[0], lambda r: r.x_dense if r.x_dense is not None else r.x),
                       (ax[1], lambda r: r.u)):
            v = np.concatenate([np.ravel(get(r)) for r in calm])
            v = v[np.isfinite(v)]
            if v.size:
                lo, hi = float(v.min()), float(v.max())
                pad = 0.15 * max(hi - lo, _C.ROUNDOFF_RTOL)
                a.set_ylim(lo - pad, hi + pad)
        ax[0].text(0.01, 0.02, "diverged schemes leave the axes (red line: where they "
                   "stopped)", transform=ax[0].transAxes, fontsize=7, color=_DIVERGED)
    ax[0].set_ylabel("state x(t)")
    ax[1].set_ylabel("control u(t)")
    ax[2].set_ylabel("‖x_k‖₂ (log scale)")
    ax[2].set_xlabel(TIME_LABEL)
    for a in ax:
        a.grid(alpha=0.3, which="both")
        _outside_legend(a)
    if title:
        fig.suptitle(title + " (all schemes on shared axes; dashed verticals: settling times)")
    return fig


def _norm_limits(a, values, tol: float, settled: bool) -> bool:
    """The y range of a log-scale norm panel (the one rule for every figure): from a decade
    below min(values, tol) -- but never below 1e−6·tol, so that rounding-level residues of
    a dead-beat tail (1e−300) run off the bottom instead of compressing the rest -- to a
    decade above the largest finite value. Returns whether the settling line belongs on the
    panel (some run settled or came within 100·tol)."""
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v) & (v > 0)]
    show_tol = bool(settled)
    if finite.size:
        fmin = float(finite.min())
        show_tol = show_tol or fmin < 100.0 * tol
        lo = min(fmin, tol) / 10.0 if show_tol else fmin / 10.0
        lo = max(lo, tol * NORM_AXIS_DECADES, _C.SCALE_FLOOR)
        big = PLOT_MAX  # matplotlib's log-axis margins overflow near the float maximum
        hi = min(float(finite.max()), big / 10.0) * 10.0
        with np.errstate(over="ignore"):
            a.set_ylim(lo, min(max(hi, lo * 100), big))
    else:  # ‖x_k‖ = 0 throughout (x0 = 0): nothing to draw on a log axis
        a.set_ylim(tol * 1e-3, 1.0)
    return show_tol


def _outside_legend(a) -> None:
    """The legend to the right of the axes, where it cannot hide a curve."""
    a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False,
             borderaxespad=0.0)


def _column(ax, r, hn, tol, legend: bool = True):
    met = r.metrics
    n = r.x.shape[1]
    m = r.u.shape[1]
    t_end = float(r.t[-1])
    # --- states
    a = ax[0]
    if r.t_dense is not None:
        ts, xs = r.t_dense, r.x_dense
    else:
        ts, xs = r.t, r.x
    xs, x_clipped = _drawable(xs)
    us, u_clipped = _drawable(r.u)
    for i in range(n):
        a.plot(ts, xs[:, i], lw=1.1, label=f"$x_{{{i + 1}}}$")
    a.set_title(SCHEME_TITLES.get(r.name, r.name), fontsize=10)
    a.set_ylabel("state x(t)")
    if legend:
        _outside_legend(a)
    a.grid(alpha=0.3)
    # --- control (staircase: u_k held on [t_k, t_{k+1}))
    a = ax[1]
    k = min(len(r.u), len(r.t))
    if k:
        te = np.append(r.t[:k], r.t[k] if k < len(r.t) else r.t[k - 1] + r.h)
        with np.errstate(invalid="ignore"):
            for j in range(m):
                uu = np.append(us[:k, j], us[k - 1, j])
                a.step(te, uu, where="post", lw=1.0,
                       label=f"$u_{{{j + 1}}}$" if m > 1 else "$u$")
    a.set_ylabel("control u(t)")
    if legend:
        _outside_legend(a)
    a.grid(alpha=0.3)
    for b, clipped in ((ax[0], x_clipped), (ax[1], u_clipped)):
        if clipped:
            b.text(0.02, 0.96, f"values beyond ±{PLOT_MAX:.0e} not drawn", transform=b.transAxes,
                   ha="left", va="top", fontsize=7, color=_DIVERGED)
    for b, v in ((ax[0], xs), (ax[1], us)):  # identically zero data (x0 = 0): no flat axis
        with np.errstate(invalid="ignore"):
            fin = np.asarray(v)[np.isfinite(v)]
        if fin.size == 0 or fin.max() == fin.min():
            c = float(fin[0]) if fin.size else 0.0
            w = max(1.0, 0.1 * abs(c))
            b.set_ylim(c - w, c + w)
    # --- log-scale norms
    a = ax[2]
    with np.errstate(over="ignore", invalid="ignore"):
        nr = norm2(r.x, axis=1)
    with np.errstate(invalid="ignore"):
        pos = np.where((nr > 0) & (nr <= PLOT_MAX), nr, np.nan)
    a.semilogy(r.t, pos, ".-", ms=2.5, lw=0.8, label=r"$\|x_k\|_2$")
    if hn is not None:
        hv = np.asarray(hn, dtype=float)[: len(r.t)]
        with np.errstate(invalid="ignore"):
            hv = np.where((hv > 0) & (hv <= PLOT_MAX), hv, np.nan)
        a.semilogy(r.t[: len(hv)], hv, "--", lw=0.9,
                   label=r"$\|x_k\|_{\mathbf{d}}$")
    a.set_xlabel(TIME_LABEL)
    a.set_ylabel("norm (log scale)")
    a.grid(alpha=0.3, which="both")
    st = met.get("settling_time")
    show_tol = _norm_limits(a, pos, tol, st is not None)
    if show_tol:
        a.axhline(tol, color="0.5", lw=0.7, ls=":", label=f"tol {tol:.0e}")
    if legend:
        _outside_legend(a)
    if st is not None:
        for b in ax:
            b.axvline(st, color=_SETTLED, lw=0.9, ls="--")
        a.text(0.98, 0.95, f"‖x‖₂ ≤ {tol:.0e} for t ≥ {num(st)}", transform=a.transAxes,
               ha="right", va="top", fontsize=8, color=_SETTLED)
    elif not met.get("diverged"):
        res = met.get("residual_amplitude")
        if res is not None:
            a.text(0.98, 0.95, f"no settling; residual {res:.3g}", transform=a.transAxes,
                   ha="right", va="top", fontsize=8)
    if met.get("diverged"):
        td = met.get("diverged_at")
        td = t_end if td is None else td
        for b in ax:
            b.axvline(td, color=_DIVERGED, lw=1.2)
        ax[0].text(0.02, 0.04, f"DIVERGED at t = {num(td)}", transform=ax[0].transAxes,
                   ha="left", va="bottom", fontsize=9, color=_DIVERGED, fontweight="bold")
        ax[0].text(0.02, 0.13, met.get("diverged_reason") or "", transform=ax[0].transAxes,
                   ha="left", va="bottom", fontsize=7, color=_DIVERGED)


def runs_figure(runs: Sequence, title: str | None = None,
                settle_tol: float = _C.SETTLE_TOL) -> Figure:
    """Figure of a Monte Carlo study, one column per scheme
    (:class:`~homdisc_cli.simulation.montecarlo.RunsResult`).

    Top: the percentile bands of ‖x_k‖₂ over the runs (5–95 % and 25–75 % shaded, the
    median as a line, the envelope min–max dotted) on a log axis; a run that stopped
    (diverged) counts above every running one. Bottom: the histogram of the settling
    times of the runs that settled below ``settle_tol``, with the number that did not.

    Parameters
    ----------
    runs : sequence of RunsResult
        One column each.
    title : str, optional
        Figure title.
    settle_tol : float, optional
        The settling threshold drawn on the norm panel.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ncol = max(1, len(runs))
    fig = Figure(figsize=(4.2 * ncol + 0.6, 6.4), layout="constrained")
    axes = fig.subplots(2, ncol, squeeze=False)
    floor = settle_tol * 1e-3  # exact zeros are drawn here, below the settling line
    for j, r in enumerate(runs):
        ax, hx = axes[0, j], axes[1, j]
        b = r.bands((0, 5, 25, 50, 75, 95, 100))
        with np.errstate(invalid="ignore"):
            b = np.where(np.isfinite(b), np.maximum(b, floor), np.nan)
        b, _ = _drawable(b)
        ax.fill_between(r.t, b[:, 1], b[:, 5], color="tab:blue", alpha=0.2, lw=0,
                        label="5–95 %")
        ax.fill_between(r.t, b[:, 2], b[:, 4], color="tab:blue", alpha=0.4, lw=0,
                        label="25–75 %")
        ax.plot(r.t, b[:, 3], color="tab:blue", lw=1.2, label="median")
        ax.plot(r.t, b[:, 0], color="0.4", lw=0.7, ls=":", label="min / max")
        ax.plot(r.t, b[:, 6], color="0.4", lw=0.7, ls=":")
        ax.axhline(settle_tol, color=_SETTLED, lw=0.8, ls="--", label=f"tol {num(settle_tol)}")
        ax.set_yscale("log")
        ax.set_xlabel(TIME_LABEL)
        ax.set_ylabel("‖x_k‖₂ over the runs")
        nd = int(np.sum(r.metrics["diverged"]))
        ax.set_title(f"{SCHEME_TITLES.get(r.name, r.name)}: {r.runs} runs"
                     + (f", {nd} diverged" if nd else ""), fontsize=10)
        if j == 0:
            ax.legend(fontsize=7, loc="upper right")
        st = np.asarray(r.metrics["settling_time"], dtype=float)
        ok = st[np.isfinite(st)]
        if ok.size:
            hx.hist(ok, bins=min(40, max(5, int(np.sqrt(ok.size)))), color="tab:green",
                    alpha=0.8)
        hx.set_xlim(float(r.t[0]), float(r.t[-1]))
        hx.set_xlabel(f"settling time (s), ‖x‖₂ ≤ {num(settle_tol)}")
        hx.set_ylabel("runs")
        hx.set_title(f"{ok.size} of {r.runs} runs settled", fontsize=9)
    if title:
        fig.suptitle(title + " — Monte Carlo", fontsize=11)
    return fig
