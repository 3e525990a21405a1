"""Batch reports: ``summary.csv``, ``summary.md`` and ``junit.xml``."""

from __future__ import annotations

import io
import json
import math
import time
from typing import Any

from ..registry import SCHEMES


def _schemes_in(rows: list[dict[str, Any]]) -> list[str]:
    found = {s for r in rows for s in (r.get("settling_time") or {})}
    return [s for s in SCHEMES if s in found] + sorted(found - set(SCHEMES))


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"), sort_keys=True)
    return str(v)


#: columns of the stages that run only on request (tune, export)
_OPTIONAL_COLUMNS = ("certificate_reused", "tuned_holds", "tuned_k_star", "tuned_mu", "tuned_rho",
                     "export_verified")


def summary_csv(rows: list[dict[str, Any]]) -> str:
    """``summary.csv``: one line per case; per-scheme settling time, divergence, residual
    and input-peak columns.

    Parameters
    ----------
    rows : list of dict
        The case rows.

    Returns
    -------
    str
    """
    import csv

    schemes = _schemes_in(rows)
    header = ["name", "status", "exit_code", "source", "params", "holds", "k_star",
              "kstar_worst", "kstar_margin", "k1_holds", "r_star"]
    header += [f"settling_{s}" for s in schemes] + [f"diverged_{s}" for s in schemes]
    header += [f"residual_{s}" for s in schemes] + [f"max_input_{s}" for s in schemes]
    # the opt-in stages' columns, only when some case ran them
    extra = [k for k in _OPTIONAL_COLUMNS if any(k in r for r in rows)]
    header += extra + ["wall_time_s", "error", "verdict"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        st, dv = r.get("settling_time") or {}, r.get("diverged") or {}
        line = [r.get("name"), r.get("status"), r.get("exit_code"), r.get("source"),
                r.get("params") or None, r.get("holds"), r.get("k_star"),
                r.get("kstar_worst"), r.get("kstar_margin"), r.get("k1_holds"),
                r.get("r_star")]
        line += [st.get(s) for s in schemes] + [dv.get(s) for s in schemes]
        rs, mi = r.get("residual_amplitude") or {}, r.get("max_input") or {}
        line += [rs.get(s) for s in schemes] + [mi.get(s) for s in schemes]
        line += [r.get(k) for k in extra]
        line += [r.get("wall_time_s"), r.get("error") or r.get("failure"), r.get("verdict")]
        w.writerow([_csv_cell(v) for v in line])
    return buf.getvalue()


def _md_cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def summary_md(rows: list[dict[str, Any]], totals: dict[str, Any]) -> str:
    """``summary.md``: a Markdown table (name, status, verdict, k*, settling times,
    divergences, wall time) and the totals.

    Parameters
    ----------
    rows : list of dict
        The case rows.
    totals : dict
        The batch totals.

    Returns
    -------
    str
    """
    lines = [
        "# homdisc batch",
        "",
        f"{totals['cases']} case(s): {totals['ok']} ok, {totals['failed']} failed, "
        f"{totals['error']} error; exit code {totals['exit_code']}; "
        f"stages {','.join(totals['stages'])}; wall time {totals['wall_time_s']:.1f} s.",
        "",
        "| case | status | verdict | k* | settling time | diverged | wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        st = r.get("settling_time") or {}
        dv = r.get("diverged") or {}
        settle = ", ".join(f"{s} {'never' if t is None else _md_cell(t)}"
                           for s, t in st.items()) or "-"
        div = ", ".join(s for s, d in dv.items() if d) or ("none" if dv else "-")
        status = r["status"]
        if r.get("error") or r.get("failure"):
            status += f": {_md_cell(r.get('error') or r.get('failure'))}"
        holds = r.get("holds")
        verdict = "-" if holds is None else ("holds on the grid" if holds else "does not hold")
        ks = r.get("k_star")
        kstar = ", ".join(_md_cell(k) for k in ks) if isinstance(ks, list) else _md_cell(ks)
        lines.append(
            f"| {_md_cell(r['name'])} | {status} | {verdict} | {kstar} | {settle} | {div} | "
            f"{_md_cell(r.get('wall_time_s'))} |"
        )
    return "\n".join(lines) + "\n"


def junit_xml(rows: list[dict[str, Any]], totals: dict[str, Any], suite: str = "homdisc") -> str:
    """JUnit XML: one ``<testcase>`` per case.

    ``<failure>`` for a failed checked property, ``<error>`` for a bad spec / stage error.

    Parameters
    ----------
    rows : list of dict
        The case rows.
    totals : dict
        The batch totals.
    suite : str, optional
        Test-suite name.

    Returns
    -------
    str
    """
    import xml.etree.ElementTree as ET

    root = ET.Element("testsuites", {
        "name": suite, "tests": str(len(rows)), "failures": str(totals["failed"]),
        "errors": str(totals["error"]), "time": f"{totals['wall_time_s']:.3f}",
    })
    ts = ET.SubElement(root, "testsuite", {
        "name": suite, "tests": str(len(rows)), "failures": str(totals["failed"]),
        "errors": str(totals["error"]), "skipped": "0",
        "time": f"{totals['wall_time_s']:.3f}",
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S"),
    })
    props = ET.SubElement(ts, "properties")
    ET.SubElement(props, "property", {"name": "stages", "value": ",".join(totals["stages"])})
    for r in rows:
        tc = ET.SubElement(ts, "testcase", {
            "classname": f"{suite}.batch", "name": str(r["name"]),
            "file": str(r.get("source") or ""),
            "time": f"{(r.get('wall_time_s') or 0.0):.3f}",
        })
        details = json.dumps({k: r.get(k) for k in (
            "params", "holds", "k_star", "kstar_margin", "k1_holds", "r_star", "verdict",
            "settling_time", "diverged", "stages")}, indent=1, default=str)
        if r["status"] == "error":
            el = ET.SubElement(tc, "error", {"message": r.get("error") or "error",
                                             "type": "error"})
            el.text = (r.get("traceback") or r.get("error") or "") + "\n" + details
        elif r["status"] == "failed":
            el = ET.SubElement(tc, "failure", {"message": r.get("failure") or "failed",
                                               "type": "failure"})
            el.text = details
        else:
            ET.SubElement(tc, "system-out").text = details
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
