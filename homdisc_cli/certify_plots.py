"""Figures of ``homdisc certify`` (matplotlib, Agg; no pyplot global state).

- :func:`lambda_min_figure`: δ ↦ λ_min(Δ(δ)) of Remark 3 (left: linear axes as in
  the paper's Fig. 1; right: ‖M_{δĥ}(1)‖ on log δ, the same test), failing grid
  points in red.
- :func:`theta_figure`: worst ‖Θ_k(δ,v)v‖_d over the sphere samples against δ, one line
  per k = 1..k_max, the level 1 of Theorem 5, k* (if found) bold, and the
  continuous-time value (1 + sign(μ)kδ/n)^{−1/μ} of ‖x(kδĥ)‖_d from ‖x(0)‖_d = 1 dashed.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure  # a bare Figure renders with Agg; pyplot is not used

__all__ = ["lambda_min_figure", "theta_figure", "continuous_reference"]

_FAIL = "tab:red"
_OK = "tab:blue"


def continuous_reference(mu: float, n: int, k: int, deltas) -> np.ndarray:
    """‖x(t)‖_d at t = kδĥ for the continuous closed loop from ‖x(0)‖_d = 1:
    ‖x(t)‖_d^{−μ} = 1 + μρt and μρkδĥ = sign(μ)·kδ/n (0 once reached for μ < 0)."""
    deltas = np.asarray(deltas, dtype=float)
    base = 1.0 + np.sign(mu) * k * deltas / n
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(base > 0, np.power(np.maximum(base, 1e-300), -1.0 / mu), 0.0)
    return out


def lambda_min_figure(cert, title: str | None = None) -> Figure:
    d = np.asarray(cert.deltas)
    lam = np.asarray(cert.lambda_min)
    bad = ~(lam > 0)
    fig = Figure(figsize=(10.0, 4.0), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    ax1.plot(d, lam, color=_OK, lw=1.5, label="λ_min(Δ(δ))")
    ax2.plot(d, cert.M_norm, color=_OK, lw=1.5, label="‖M_δ(1)‖ (P-induced)")
    if np.any(bad):
        ax1.plot(d[bad], lam[bad], "o", ms=3, color=_FAIL, label="≤ 0: k* = 1 fails")
        ax2.plot(d[bad], np.asarray(cert.M_norm)[bad], "o", ms=3, color=_FAIL,
                 label="≥ 1: k* = 1 fails")
    ax1.axhline(0.0, color="k", lw=0.8)
    ax2.axhline(1.0, color="k", lw=0.8)
    for ax in (ax1, ax2):
        ax.axvline(cert.r_star, color="0.5", lw=0.8, ls=":")
        ax.set_xlabel("δ  (sampling step δĥ)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    ax1.set_xlim(0.0, float(d[-1]) * 1.02)
    ax1.set_ylabel("λ_min(Δ(δ)),   Δ(δ) = P − M_δ(1)ᵀ P M_δ(1)")
    ax1.set_title("λ_min(Δ(δ)) (as in the paper's Fig. 1)", fontsize=10)
    ax2.set_xscale("log")
    ax2.set_ylabel("‖M_δ(1)‖ = max_{‖v‖=1} ‖Θ_1(δ,v)v‖")
    ax2.set_title("the same test: ‖M_δ(1)‖ < 1 ⇔ λ_min(Δ(δ)) > 0", fontsize=10)
    verdict = "holds" if cert.k1_holds else "fails"
    fig.suptitle(
        (f"{title}: " if title else "")
        + f"k* = 1 test {verdict} on {cert.delta_points} grid points of "
        f"[{d[0]:.3g}, {d[-1]:.4g}], r* = {cert.r_star:.4g}; M_δ(1) = M at step δĥ",
        fontsize=10,
    )
    return fig


def theta_figure(cert, title: str | None = None) -> Figure:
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
    ax.set_xlabel("δ  (sampling step δĥ)")
    ax.set_ylabel(f"max over sphere samples of ‖Θ_k(δ,v)v‖_d   (clipped at {floor:g})")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=7, ncol=2, loc="best")
    if ks is not None:
        head = f"k* = {ks} found, margin {cert.margin:.6g} < 1"
    else:
        head = f"no k* ≤ {cert.k_max} found"
    fig.suptitle(
        (f"{title}: " if title else "") + head + f" (grid {cert.grid_text})", fontsize=10
    )
    return fig


def _cmap(name: str):
    from matplotlib import colormaps

    return colormaps[name]
