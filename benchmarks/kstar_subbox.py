#!/usr/bin/env python
"""Benchmark of the k > 1 branch and bound (``make bench-kstar``): two sub-boxes of the
paper_si_fxt proof decided to the end, and the share of the whole domain proven in a
fixed number of boxes.

- ``subbox``: k = 3 on δ ∈ [1.2, 1.26] × one quarter of face 0 (face coordinates in
  [0, 1]²), 16 δ-pieces, with the small-δ argument after each step (δ₁(m) = δ₀ for
  μ > 0), no box or time limit: boxes evaluated, wall time (min / median / max over
  ``--repeats``) with 1 and with 2 worker processes; the two runs must give the same
  boxes.
- ``subbox_high``: the same on δ ∈ [1.95, R] (the hardest part of the domain), 2 workers.
- ``share``: k = 3 on the whole [δ₀, R] × sphere with 8 000 boxes: the proven
  fraction, with and without the small-δ argument after each step.
- ``ft_subbox``: paper_si_ft, k = 3 on δ ∈ [0.6, 0.65] × the sixteenth [−0.5, 0]² of
  face 0 (one of the hardest parts of that proof), 2 workers, decided to the end, with
  and without the one-step ratio table (:mod:`homdisc_cli.verified.ratio`).

δ₀ is the end of the first proven range of a k = 1 cover (computed, about a minute) and
R the proven radius (both as in ``homdisc certify --verified``). BLAS / OpenMP pools are
pinned to one thread (the proof does not use them; the float code it calls does). Writes
``out/bench_kstar.json`` (``--out``).

Usage: ``python benchmarks/kstar_subbox.py [--out out/bench_kstar.json] [--repeats 1]
[--skip-share]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from fractions import Fraction
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

from homdisc_cli.certificate.driver import certify_design  # noqa: E402
from homdisc_cli.spec.config import load_spec  # noqa: E402
from homdisc_cli.synthesis.design import design_controller  # noqa: E402
from homdisc_cli.verified import arb as ab  # noqa: E402
from homdisc_cli.verified import kstar as ks  # noqa: E402
from homdisc_cli.verified.cover import prove_k1  # noqa: E402
from homdisc_cli.verified.model import ArbModel  # noqa: E402
from homdisc_cli.verified.radius import verified_radius  # noqa: E402

CONFIG = ROOT / "configs" / "paper_si_fxt.yaml"
CONFIG_FT = ROOT / "configs" / "paper_si_ft.yaml"


def _quarter_roots(face: int, part=((0.0, 1.0), (0.0, 1.0))):
    def roots(n, d1, r, nd):
        e = [d1 + (r - d1) * i / nd for i in range(nd + 1)]
        e[0], e[-1] = d1, r
        return [ks.Box(face, (a, b), part) for a, b in zip(e, e[1:], strict=False)]
    return roots


def _proven_share(done, roots) -> float:
    tot = sum((b.volume() for b in roots), Fraction(0))
    return float(sum((b.volume() for b, st, _ in done if st == ks.PROVEN), Fraction(0)) / tot)


def subbox(model, d0: float, lo: float, hi: float, workers: int, repeats: int) -> dict:
    full = ks._initial_boxes
    ks._initial_boxes = _quarter_roots(0)
    try:
        times, keys = [], None
        for _ in range(repeats):
            t0 = time.perf_counter()
            done, splits, roots, ev, stopped, _ = ks.branch_and_bound(
                model, 3, lo, hi, 10**8, float("inf"), initial_delta_pieces=16,
                settle={1: d0, 2: d0}, workers=workers)
            times.append(time.perf_counter() - t0)
            keys = [(b.key(), st) for b, st, _ in done]
    finally:
        ks._initial_boxes = full
    return {"delta": [lo, hi], "workers": workers, "boxes": ev, "final": len(done),
            "stopped_by": stopped,
            "proven_share": _proven_share(done, roots),
            "wall_s": {"min": min(times), "median": statistics.median(times),
                       "max": max(times)}, "_keys": keys}


def share(model, d0: float, R: float, settle: bool, workers: int) -> dict:
    t0 = time.perf_counter()
    done, _, roots, ev, stopped, _ = ks.branch_and_bound(
        model, 3, d0, R, 8000, float("inf"), settle={1: d0, 2: d0} if settle else None,
        workers=workers)
    return {"settle": settle, "boxes": ev, "proven_share": _proven_share(done, roots),
            "wall_s": time.perf_counter() - t0}


def ft_subbox(repeats: int) -> dict:
    d = design_controller(**load_spec(CONFIG_FT).design_kwargs())
    model = ArbModel(d)
    cert = certify_design(d)
    R = verified_radius(model, cert.radius.value, cert.r_star).R
    cover = prove_k1(model, R, time_budget=600, max_boxes=10**6, prefix_only=True)
    d0 = cover.covered("proven")[0][1]
    c = ks.one_step_ratio_lower(model, d0)
    settle = {m: ks.small_delta_end(model, d0, m, c) for m in (1, 2)}
    full, table = ks._initial_boxes, ks.Frame.ratio_table
    ks._initial_boxes = _quarter_roots(0, ((-0.5, 0.0), (-0.5, 0.0)))
    out = []
    try:
        for use in (True, False):
            if not use:
                ks.Frame.ratio_table = lambda self: None
            times = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                done, _, roots, ev, stopped, _ = ks.branch_and_bound(
                    model, 3, 0.6, 0.65, 10**8, float("inf"), initial_delta_pieces=8,
                    settle=settle, workers=2)
                times.append(time.perf_counter() - t0)
            out.append({"ratio_table": use, "boxes": ev, "final": len(done),
                        "proven_share": _proven_share(done, roots), "stopped_by": stopped,
                        "wall_s": {"min": min(times), "median": statistics.median(times),
                                   "max": max(times)}})
    finally:
        ks._initial_boxes, ks.Frame.ratio_table = full, table
    return {"config": CONFIG_FT.name, "delta": [0.6, 0.65], "face": 0,
            "face_box": [[-0.5, 0.0], [-0.5, 0.0]], "runs": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/bench_kstar.json")
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--skip-share", action="store_true")
    a = ap.parse_args()
    d = design_controller(**load_spec(CONFIG).design_kwargs())
    out: dict = {"config": CONFIG.name, "cpus": os.cpu_count()}
    with ab.precision(128):
        model = ArbModel(d)
        cert = certify_design(d)  # the float certificate's radius, as certify --verified
        R = verified_radius(model, cert.radius.value, cert.r_star).R
        t0 = time.perf_counter()
        cover = prove_k1(model, R, time_budget=600, max_boxes=10**6, prefix_only=True)
        pr = cover.covered("proven")
        d0 = pr[0][1]
        out["k1"] = {"R": R, "delta0": d0, "pieces": cover.boxes,
                     "wall_s": time.perf_counter() - t0}
        runs = [subbox(model, d0, 1.2, 1.26, w, a.repeats) for w in (1, 2)]
        same = runs[0].pop("_keys") == runs[1].pop("_keys")
        out["subbox"] = {"runs": runs, "same_boxes": same}
        high = subbox(model, d0, 1.95, R, 2, a.repeats)
        high.pop("_keys")
        out["subbox_high"] = high
        if not a.skip_share:
            out["share_8000_boxes"] = [share(model, d0, R, s, 2) for s in (False, True)]
        out["ft_subbox"] = ft_subbox(a.repeats)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2))
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
