"""Terminal tables and number formatting (presentation only; no math).

The rich tables the CLI prints (:func:`design_table`, :func:`simulate_table`,
:func:`certificate_table`, ...), built from the JSON-ready dicts of the app layer.
Numbers are formatted by :mod:`homdisc_cli.core.text` (re-exported here: ``num``, ``vec``,
``mat``, ``one_line``, ``field_path``). ``rich`` is imported only inside the table builders.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from typing import Any

from ..core.text import field_path, mat, num, one_line, vec

__all__ = [
    "num",
    "vec",
    "mat",
    "one_line",
    "field_path",
    "design_table",
    "simulate_table",
    "runs_table",
    "certificate_table",
]


def _parts(d: Mapping[str, Any], multi: bool) -> list[Mapping[str, Any]]:
    blocks = d.get("blocks")
    return list(blocks) if multi and isinstance(blocks, list) and blocks else [d]


def _table(title: str | None, parts: list, no_wrap: bool, **kw: Any) -> Any:
    """A quantity/value table (one value column per block)."""
    from rich.table import Table

    table = Table(title=title, title_justify="left", **kw)
    table.add_column("quantity", style="bold", no_wrap=no_wrap)
    for i in range(len(parts)):
        table.add_column(f"block {i + 1}" if len(parts) > 1 else "value", overflow="fold")
    return table


def _rows(table: Any, parts: list, rows: Iterable[tuple[str, Callable[[Any], str]]]) -> None:
    for label, fn in rows:
        cells = []
        for p in parts:
            try:
                cells.append(fn(p))
            except (KeyError, TypeError, IndexError, ValueError):
                cells.append("-")
        table.add_row(label, *cells)


_DESIGN_ROWS: list[tuple[str, str, Callable[[Any], str]]] = [
    ("source", "source", num),
    ("objective", "objective", num),
    ("mu", "mu", num),
    ("rho", "rho", num),
    ("n_tilde", "n_tilde", num),
    ("G_d", "Gd", mat),
    ("K0", "K0", mat),
    ("K", "K", mat),
    ("alpha", "alpha", num),
    ("beta", "beta", num),
    ("LMI residual", "lmi_residual", num),
    ("LMI residual (given X, Y)", "lmi_residual_given", num),
    ("min eig X", "x_min_eig", num),
    ("min eig G_dX+XG_dᵀ", "gdx_min_eig", num),
    ("Assumption 1", "assumption1", num),
    ("plant", "plant_note", str),
]


def design_table(title: str, gains: Mapping[str, Any]) -> Any:
    """A rich Table of a ``gains`` dict (one column per block for a multi-input design).

    Parameters
    ----------
    title : str
        Table title.
    gains : mapping
        The ``gains.json`` content (``homdisc_cli.app.design.design_gains``).

    Returns
    -------
    rich.table.Table
    """
    parts = _parts(gains, multi=True)
    table = _table(title, parts, no_wrap=False, show_header=len(parts) > 1)

    def cell(key: str, fmt: Callable[[Any], str]) -> Callable[[Any], str]:
        def f(p: Mapping[str, Any]) -> str:
            v = p.get(key)
            try:
                return "-" if v is None else fmt(v)
            except (TypeError, ValueError, IndexError):
                return str(v)

        return f

    _rows(table, parts, [(label, cell(key, fmt)) for label, key, fmt in _DESIGN_ROWS
                         if any(key in p for p in parts)])
    return table


def simulate_table(title: str, summary: Mapping[str, Any]) -> Any:
    """A rich Table of a simulation ``summary`` (one row per scheme).

    Parameters
    ----------
    title : str
        Table title.
    summary : mapping
        The ``summary.json`` content (``homdisc_cli.app.simulate``).

    Returns
    -------
    rich.table.Table
    """
    from rich import box
    from rich.table import Table

    def g(x: Any) -> str:
        return num(x, ".4g")

    th = summary.get("theory") or {}
    mus = [b.get("mu", 0) for b in th.get("blocks", [th])]
    # the time to enter ‖x‖_d ≤ 1 is what μ > 0 promises (those loops never settle)
    unit = any(m > 0 for m in mus) and any(
        "time_to_unit_ball" in m for m in summary.get("schemes", {}).values())
    caption = ("settled: first t_k with ‖x‖₂ ≤ tol from then on; "
               + ("‖x‖_d≤1: first t_k inside the unit ball of the homogeneous norm; "
                  if unit else "")
               + "final, max, residual (last 20% of the horizon): ‖x‖₂; times in s")
    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, padding=(0, 1),
                  pad_edge=False, caption=caption, caption_justify="left")
    # times in s, norms ‖x‖₂ (the caption says so)
    cols = ["scheme", "settled", "‖x‖_d≤1", "final", "max", "residual", "diverged"]
    if not unit:
        cols.remove("‖x‖_d≤1")
    for col in cols:
        table.add_column(col, justify="left" if col == "scheme" else "right", no_wrap=True,
                         min_width={"scheme": 13, "diverged": 8}.get(col))
    for name, m in summary.get("schemes", {}).items():
        div = f"t = {g(m.get('diverged_at'))}" if m.get("diverged") else "no"
        cells = [name, g(m.get("settling_time")), g(m.get("time_to_unit_ball")),
                 g(m.get("final_norm")), g(m.get("max_norm")), g(m.get("residual_amplitude")),
                 div]
        if not unit:
            del cells[2]
        table.add_row(*cells)
    return table


def runs_table(title: str, runs: Mapping[str, Any]) -> Any:
    """A rich Table of a Monte Carlo study (``summary["runs"]``): per scheme, the median
    and the 5–95 % range of the settling time and the residual, and the runs that
    settled / diverged.

    Parameters
    ----------
    title : str
        Table title.
    runs : mapping
        ``summary.json → runs`` (``homdisc_cli.app.simulate.runs_summary``).

    Returns
    -------
    rich.table.Table
    """
    from rich import box
    from rich.table import Table

    def g(x: Any) -> str:
        return num(x, ".3g")

    n = runs.get("runs")
    table = Table(title=f"{title} ({n} runs)", title_justify="left", box=box.SIMPLE_HEAD,
                  padding=(0, 1), pad_edge=False, caption_justify="left",
                  caption="T: settling time (s), over the runs that settled; res: residual, "
                  "max ‖x‖₂ over the last 20% of the horizon, over all runs; med: median")
    cols = ("scheme", "settled", "T med", "T 95%", "res med", "res 95%", "diverged")
    for col in cols:
        table.add_column(col, justify="left" if col == "scheme" else "right", no_wrap=True,
                         min_width={"scheme": 13}.get(col))
    for name, m in runs.get("schemes", {}).items():
        st, rs = m["settling_time"], m["residual_amplitude"]
        table.add_row(name, f"{m['settled']}", g(st.get("p50")), g(st.get("p95")),
                      g(rs.get("p50")), g(rs.get("p95")), f"{m['diverged']}")
    return table


def theory_lines(summary: Mapping[str, Any]) -> list[str]:
    """What the theory promises beside what was measured (``summary["theory"]``): the
    settling time T(x0) for μ < 0; for μ > 0 the time to enter ‖x‖_d ≤ 1 and its bound
    1/(ρμ) from any x0 (these loops reach 0 only asymptotically)."""
    th = summary.get("theory") or {}
    parts = th.get("blocks") if "blocks" in th else [th]
    out = []
    for i, p in enumerate(parts):
        if not p:
            continue
        who = f"block {i + 1}: " if len(parts) > 1 else ""
        if p.get("mu", 0) < 0:
            out.append(
                f"theory ({who}continuous loop, Theorem 3): settles exactly at T(x0) = "
                f"‖x0‖_d^(−μ)/(−μρ) = {num(p.get('settling_time'), '.4g')} s "
                f"(‖x0‖_d = {num(p.get('hnorm_x0'), '.4g')})"
                + ("; couplings from later blocks can delay it"
                   if who and i < len(parts) - 1 else "")
            )
        else:
            out.append(
                f"theory ({who}continuous loop, Theorem 3): enters ‖x‖_d ≤ 1 at "
                f"{num(p.get('time_to_unit_ball'), '.4g')} s from this x0, and within "
                f"1/(ρμ) = {num(p.get('time_to_unit_ball_bound'), '.4g')} s from any x0; "
                "μ > 0 converges to 0 only asymptotically, so 'settled at' below a tolerance "
                "may stay '-'"
            )
    return out


def certificate_table(cert: Mapping[str, Any], title: str | None = None) -> Any:
    """A rich Table with the quantities of the consistency theorem (one column per block
    for a multi-input certificate).

    Parameters
    ----------
    cert : mapping
        The ``certificate.json`` content (``homdisc_cli.app.certify``).
    title : str, optional
        Table title.

    Returns
    -------
    rich.table.Table
    """
    from rich import box

    if cert.get("plant") == "general":
        return general_certificate_table(cert, title)
    parts = _parts(cert, multi=bool(cert.get("multi_input")))
    table = _table(title, parts, no_wrap=True, box=box.SIMPLE_HEAD, padding=(0, 1),
                   pad_edge=False)
    g = num
    _rows(table, parts, [
        ("mu, rho", lambda p: f"{g(p['mu'])}, {g(p['rho'])}"),
        ("ĥ = 1/(|μ|ρn)", lambda p: g(p["hhat"])),
        ("‖F_ĥ^n‖ (nilpotency residual)", lambda p: g(p["F_nilpotency_residual"], ".3g")),
        ("radius", lambda p: f"{p['radius']['name']} = {g(p['radius']['value'])}"
         + (" (a bound)" if p["radius"]["is_bound"] else "")),
        ("r*", lambda p: g(p["r_star"])),
        ("radius at h", lambda p: "-" if not p.get("radius_at_h") else
         f"{g(p['radius_at_h']['value'])} (h = {g(p['radius_at_h']['h'])})"),
        ("δ grid at h ↔ ‖x‖_d", lambda p: "-" if not p.get("at_h") else
         f"[{g(p['at_h']['hnorm_min'], '.4g')}, {g(p['at_h']['hnorm_max'], '.4g')}] "
         "(δĥ = h·‖x‖_d^μ)"),
        ("x0", lambda p: "-" if p.get("at_h", {}).get("x0_hnorm") is None else
         f"‖x0‖_d = {g(p['at_h']['x0_hnorm'], '.4g')} ↔ δ = {g(p['at_h']['x0_delta'], '.4g')}"
         + ("" if p["at_h"]["x0_on_grid"] else " (off the grid)")),
        ("δ grid", lambda p: f"{p['delta_grid']['points']} pts, geometric "
         f"[{g(p['delta_grid']['min'], '.3g')}, {g(p['delta_grid']['max'], '.4g')}]"),
        ("k* = 1 (λ_min(Δ(δ)) > 0)", lambda p: g(p["k1"]["holds"])),
        ("min λ_min(Δ(δ)) at δ", lambda p: f"{g(p['k1']['lambda_min_min'], '.4g')} at "
         f"{g(p['k1']['delta_at_min'], '.4g')}"),
        ("k* found", lambda p: g(p["kstar"]["found"]) if p["kstar"]["found"] is not None
         else f"none ≤ {p['kstar']['k_max']}"),
        ("worst max‖Θ_k* v‖_d", lambda p: g(p["kstar"].get("worst"))),
        ("refined off the grid", lambda p: "-" if not p["kstar"].get("refined") else
         f"k = {p['kstar']['refined']['k']}: {g(p['kstar']['refined']['worst'], '.6g')} at "
         f"δ = {g(p['kstar']['refined']['delta'], '.4g')}"),
        ("margin (normalized)", lambda p: g(p["kstar"]["margin"])),
        ("worst ‖Θ_k v‖_d per k", lambda p: ", ".join(
            f"{e['k']}: " + ("inf" if e["worst"] is None else format(e["worst"], ".6g"))
            + ("" if e["all_below_one"] else " ✗") for e in p["kstar"]["per_k"])),
        ("samples", lambda p: f"{p['kstar']['sphere_points']} "
         f"(+{p['kstar']['extra_points_per_delta']} per δ), seed {p['kstar']['seed']}"),
        ("holds", lambda p: g(p["holds"])),
    ])
    return table


def general_certificate_table(cert: Mapping[str, Any], title: str | None = None) -> Any:
    """A rich Table of the certificate of a plant whose A is not nilpotent (at one h, on a
    range of ‖x‖_d; ``homdisc_cli.certificate.general``).

    Parameters
    ----------
    cert : mapping
        The ``certificate.json`` content with ``plant: general``.
    title : str, optional

    Returns
    -------
    rich.table.Table
    """
    from rich import box
    from rich.table import Table

    g = num
    t = Table(title=title, box=box.SIMPLE_HEAD, show_header=False, padding=(0, 1),
              pad_edge=False)
    t.add_column(no_wrap=True)
    t.add_column()
    ks = cert["kstar"]
    db = cert.get("deadbeat")
    rows = [
        ("plant", "A not nilpotent: certified at this h on a range of ‖x‖_d"),
        ("mu, rho, h", f"{g(cert['mu'])}, {g(cert['rho'])}, {g(cert['h'])}"),
        ("range of ‖x‖_d", f"[{g(cert['radius_range'][0], '.4g')}, "
         f"{g(cert['radius_range'][1], '.4g')}] ({cert['radius_range_source']})"),
        ("‖x0‖_d", "-" if cert.get("x0_hnorm") is None else g(cert["x0_hnorm"], ".4g")),
        ("‖F_h^n‖ (deadbeat residual)", g(cert["F_nilpotency_residual"], ".3g")),
        ("deadbeat r0, r1", "- (μ > 0: none)" if db is None else
         f"{g(db['r0'], '.4g')}, {g(db['r1'], '.4g')} (c = {g(db['c'], '.4g')}, closed form "
         f"r1 ≥ {g(db['r1_closed_form'], '.4g')})"),
        ("radius grid", f"{cert['grid']['radius_points']} pts, geometric "
         f"[{g(cert['grid']['r_min'], '.4g')}, {g(cert['grid']['r_max'], '.4g')}]"),
        ("k* found", g(ks["found"]) if ks["found"] is not None else f"none ≤ {ks['k_max']}"),
        ("worst ‖y_k*‖_d/‖y_0‖_d", "-" if ks["worst"] is None else format(ks["worst"], ".8g")),
        ("refined off the grid", "-" if not ks.get("refined") else
         f"{ks['refined']['worst']:.8g} at ‖x‖_d = {g(ks['refined']['r_at_worst'], '.4g')} "
         f"({ks['refined']['evaluations']} evaluations)"),
        ("worst per k", ", ".join(
            f"{e['k']}: " + ("inf" if e["worst"] is None else format(e["worst"], ".6g"))
            + ("" if e["all_below_one"] else " ✗") for e in ks["per_k"])),
        ("samples", f"{ks['sphere_points']}, seed {ks['seed']}"),
        ("holds", g(cert["holds"])),
    ]
    for a, b in rows:
        t.add_row(a, b)
    return t
