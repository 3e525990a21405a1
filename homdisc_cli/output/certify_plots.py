"""Figures of ``homdisc certify`` (matplotlib, Agg; no pyplot global state).

- :func:`lambda_min_figure`: δ ↦ λ_min(Δ(δ)) of Remark 3 (left, on a symlog axis; right:
  ‖M_{δĥ}(1)‖, the same test), failing grid points in red and counted.
- :func:`theta_figure`: worst ‖Θ_k(δ,v)v‖_d over the sphere samples against δ, one line
  per k = 1..k_max, the level 1 of Theorem 5, k* (if found) bold, and the
  continuous-time value (1 + sign(μ)kδ/n)^{−1/μ} of ‖x(kδĥ)‖_d from ‖x(0)‖_d = 1 dashed.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure  # a bare Figure renders with Agg; pyplot is not used

from ..core import constants as _C
from ..core.homogeneity import continuous_reference, delta_of_hnorm, hnorm_of_delta

__all__ = ["lambda_min_figure", "theta_figure", "ratio_figure"]

_FAIL = "tab:red"
_OK = "tab:blue"


def _hnorm_axis(ax, cert, h: float | None, x0_delta: float | None) -> None:
    """A second x axis on top: the ‖x‖_d that δ stands for at the sampling period h
    (δĥ = h·‖x‖_d^μ, homogeneity module), and x0 marked where it lies on the δ axis."""
    if h is None:
        return
    mu, hhat = float(cert.mu), float(cert.hhat)

    def fwd(dl):
        dl = np.asarray(dl, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return np.where(dl > 0, hnorm_of_delta(np.where(dl > 0, dl, 1.0), mu, hhat, h),
                            np.inf if mu < 0 else 0.0)

    def inv(r):
        r = np.asarray(r, dtype=float)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            return np.where(r > 0, delta_of_hnorm(np.where(r > 0, r, 1.0), mu, hhat, h),
                            np.inf if mu < 0 else 0.0)

    # no set_xscale on the secondary axis: it follows the parent's (log) scale through the
    # functions, and setting it again drops the reversal of a decreasing map (μ < 0:
    # larger δ stands for a smaller ‖x‖_d, so ‖x‖_d decreases left to right)
    sec = ax.secondary_xaxis("top", functions=(fwd, inv))
    sec.set_xlabel(f"‖x‖_d of the states this δ stands for at h = {h:g}", fontsize=8)
    sec.tick_params(labelsize=7)
    if x0_delta is not None and np.isfinite(x0_delta) and x0_delta > 0:
        lo, hi = ax.get_xlim()
        inside = lo <= x0_delta <= hi
        if inside:
            ax.axvline(x0_delta, color="tab:green", lw=1.0, ls="--")
        ax.annotate(
            f"x0 (δ = {x0_delta:.3g})" if inside else f"x0 at δ = {x0_delta:.3g} (off axis)",
            xy=(x0_delta if inside else (hi if x0_delta > hi else lo), 0.02),
            xycoords=("data", "axes fraction"), fontsize=7, color="tab:green",
            ha="right" if x0_delta > 0.5 * (lo + hi) or not inside else "left", va="bottom",
        )


#: the symlog λ_min axis is linear down to this fraction of the largest |λ_min| (at least)
SYMLOG_MIN = 1e-12


def _symlog_threshold(lam: np.ndarray) -> float:
    """Linear range of the symlog λ_min axis: down to the smallest |λ_min| worth seeing."""
    a = np.abs(lam[np.isfinite(lam) & (lam != 0)])
    if a.size == 0:
        return SYMLOG_MIN
    return float(max(np.min(a), SYMLOG_MIN * np.max(a), _C.SCALE_FLOOR))


def lambda_min_figure(cert, title: str | None = None, h: float | None = None,
                      x0_delta: float | None = None) -> Figure:
    """δ ↦ λ_min(Δ(δ)) (left, symlog so the region near 0 is visible) and ‖M_δ(1)‖ (right);
    failing grid points in red; with ``h``, a top axis gives the ‖x‖_d each δ stands for
    at that sampling period and ``x0_delta`` marks the initial state.

    Parameters
    ----------
    cert : Certificate
        The certificate (:class:`homdisc_cli.certificate.Certificate`).
    title : str, optional
        Figure title.
    h : float, optional
        Sampling period: adds the ‖x‖_d axis on top.
    x0_delta : float, optional
        δ of the initial state, marked.
    """
    d = np.asarray(cert.deltas)
    lam = np.asarray(cert.lambda_min)
    bad = ~(lam > 0)
    nbad = int(np.sum(bad))
    fig = Figure(figsize=(11.0, 4.6), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(d, lam, color=_OK, lw=1.5, label="λ_min(Δ(δ))")
    ax2.plot(d, cert.M_norm, color=_OK, lw=1.5, label="‖M_δ(1)‖ (P-induced)")
    if nbad:
        ax1.plot(d[bad], lam[bad], "o", ms=3, color=_FAIL,
                 label=f"≤ 0 at {nbad} of {d.size} points")
        ax2.plot(d[bad], np.asarray(cert.M_norm)[bad], "o", ms=3, color=_FAIL,
                 label=f"≥ 1 at {nbad} of {d.size} points")
    ax1.axhline(0.0, color="k", lw=0.8)
    ax2.axhline(1.0, color="k", lw=0.8)
    for ax in (ax1, ax2):
        ax.axvline(cert.r_star, color="0.5", lw=0.8, ls=":", label="δ = r*")
        ax.set_xscale("log")
        ax.set_xlabel("δ  (the certificate's sampling step is δĥ)")
        ax.grid(True, which="both", alpha=0.3)
    ax1.set_yscale("symlog", linthresh=_symlog_threshold(lam))
    ax1.set_ylabel("λ_min(Δ(δ)),   Δ(δ) = P − M_δ(1)ᵀ P M_δ(1)   (symlog)")
    ax1.set_title("k* = 1 test: λ_min(Δ(δ)) > 0 wanted", fontsize=10)
    ax2.set_ylabel("‖M_δ(1)‖ = max over ‖v‖ = 1 of ‖Θ_1(δ,v)v‖")
    ax2.set_title("the same test: ‖M_δ(1)‖ < 1 ⇔ λ_min(Δ(δ)) > 0", fontsize=10)
    for ax in (ax1, ax2):
        _hnorm_axis(ax, cert, h, x0_delta)
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.16), ncol=2,
                  frameon=False)
    verdict = (f"holds at all {d.size} grid points" if nbad == 0 else
               f"fails at {nbad} of {d.size} grid points")
    fig.suptitle(
        (f"{title}: " if title else "")
        + f"one-step test (k* = 1) {verdict}, δ ∈ [{d[0]:.3g}, {d[-1]:.4g}], "
        f"r* = {cert.r_star:.4g}",
        fontsize=10,
    )
    return fig


def theta_figure(cert, title: str | None = None, h: float | None = None,
                 x0_delta: float | None = None) -> Figure:
    """Worst ‖Θ_k(δ,v)v‖_d per k against δ; with ``h``, the top axis gives ‖x‖_d at that
    sampling period and ``x0_delta`` marks the initial state.

    Parameters
    ----------
    cert : Certificate
        The certificate (:class:`homdisc_cli.certificate.Certificate`).
    title : str, optional
        Figure title.
    h : float, optional
        Sampling period: adds the ‖x‖_d axis on top.
    x0_delta : float, optional
        δ of the initial state, marked.
    """
    d = np.asarray(cert.deltas)
    W = np.asarray(cert.worst, dtype=float)
    K = W.shape[0]
    ks = cert.kstar
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = fig.subplots()
    cmap = _cmap("viridis")
    floor = 1e-4  # values below are drawn at the bottom of the axis
    for k in range(1, K + 1):
        w = W[k - 1]
        y = np.where(np.isfinite(w), np.maximum(w, floor), np.nan)
        star = ks == k
        ax.plot(
            d,
            y,
            color="k" if star else cmap((k - 1) / max(K - 1, 1)),
            lw=2.4 if star else 1.1,
            label=f"k = {k}" + (" (k*)" if star else "") + ("" if cert.k_ok(k) else " ✗"),
            zorder=3 if star else 2,
        )
        if np.any(~np.isfinite(w)):
            ax.plot(d[~np.isfinite(w)], np.full(int(np.sum(~np.isfinite(w))), 1.0), "x",
                    color=_FAIL, ms=5)
    if ks is not None:
        ax.plot(d, np.maximum(continuous_reference(cert.mu, cert.n, ks, d), floor), "k--",
                lw=1.0, label=f"continuous time, t = {ks}δĥ")
    ax.axhline(1.0, color=_FAIL, lw=1.0, ls="-")
    ax.set_xscale("log")
    ax.set_yscale("log")
    top = np.nanmax(np.where(np.isfinite(W), W, np.nan)) if np.any(np.isfinite(W)) else 1.0
    ax.set_ylim(floor * 0.8, max(2.0, 1.5 * float(top)))
    ax.set_xlabel("δ  (the certificate's sampling step is δĥ)")
    ax.set_ylabel(f"max over sphere samples of ‖Θ_k(δ,v)v‖_d   (clipped at {floor:g})")
    ax.grid(True, which="both", alpha=0.25)
    _hnorm_axis(ax, cert, h, x0_delta)
    ax.legend(fontsize=7, ncol=1, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    if ks is not None:
        head = f"consistent: k* = {ks}, worst ‖Θ_k* v‖_d = {cert.kstar_worst:.4g} < 1"
    else:
        head = f"no k* ≤ {cert.k_max} found (some ‖Θ_k v‖_d ≥ 1 for every k)"
    fig.suptitle(
        (f"{title}: " if title else "") + head + f" (grid {cert.grid_text})", fontsize=10
    )
    return fig


def _cmap(name: str):
    from matplotlib import colormaps

    return colormaps[name]


def ratio_figure(cert, title: str | None = None) -> Figure:
    """A plant whose A is not nilpotent (:mod:`homdisc_cli.certificate.general`): the worst
    ‖y_k‖_d/‖y_0‖_d over the sphere samples against ‖y_0‖_d, one line per k, the level 1,
    k* bold, the deadbeat radii r0, r1 (μ < 0) and ‖x0‖_d marked.

    Parameters
    ----------
    cert : GeneralCertificate
        The certificate of a plant whose A is not nilpotent.
    title : str, optional
        Figure title.
    """
    r = np.asarray(cert.radii)
    W = np.asarray(cert.worst, dtype=float)
    K = W.shape[0]
    ks = cert.kstar
    fig = Figure(figsize=(8.0, 5.0), layout="constrained")
    ax = fig.subplots()
    cmap = _cmap("viridis")
    floor = 1e-4
    for k in range(1, K + 1):
        w = W[k - 1]
        y = np.where(np.isfinite(w), np.maximum(w, floor), np.nan)
        star = ks == k
        ax.plot(r, y, color="k" if star else cmap((k - 1) / max(K - 1, 1)),
                lw=2.4 if star else 1.1, zorder=3 if star else 2,
                label=f"k = {k}" + (" (k*)" if star else "") + ("" if cert.k_ok(k) else " ✗"))
    ax.axhline(1.0, color=_FAIL, lw=1.0)
    if cert.deadbeat is not None:
        for key, ls in (("r0", ":"), ("r1", "--")):
            ax.axvline(cert.deadbeat[key], color="tab:orange", lw=1.0, ls=ls,
                       label=f"{key} = {cert.deadbeat[key]:.3g} (deadbeat)")
    if cert.x0_hnorm is not None and np.isfinite(cert.x0_hnorm) and cert.x0_hnorm > 0:
        ax.axvline(cert.x0_hnorm, color="tab:green", lw=1.0, ls="--",
                   label=f"‖x0‖_d = {cert.x0_hnorm:.3g}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    top = np.nanmax(np.where(np.isfinite(W), W, np.nan)) if np.any(np.isfinite(W)) else 1.0
    ax.set_ylim(floor * 0.8, max(2.0, 1.5 * float(top)))
    ax.set_xlabel(f"‖y_0‖_d (sampling period h = {cert.h:g})")
    ax.set_ylabel(f"max over sphere samples of ‖y_k‖_d / ‖y_0‖_d   (clipped at {floor:g})")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    if ks is not None:
        head = f"k* = {ks} at h = {cert.h:g}, worst ratio {float(np.max(W[ks - 1])):.6g} < 1"
    else:
        head = f"no k* ≤ {cert.k_max} at h = {cert.h:g}"
    fig.suptitle((f"{title}: " if title else "") + head, fontsize=10)
    return fig
