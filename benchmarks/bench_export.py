#!/usr/bin/env python
"""Benchmark of ``homdisc export`` (``make bench``, after bench.py): ns per call of the
generated C consistent controller, next to the Python single call on the same states.

Cases: n = 3 (configs/paper_si_ft.yaml, h = 0.05) and n = 6 (integrator chain, μ = −0.2,
ρ = 1, SDP design, h = 0.05, as in bench.py). The C code is compiled with
``-std=c99 -Wall -Wextra -pedantic -Werror -O2`` and timed by its harness (``--bench``:
CPU time of a loop over the states); states have ‖x‖ log-uniform in 1e-3..1e3 ("typical",
the operating range of a loop) and in 1e-300..1e300 ("full range"). min/median/max over
repeats. BLAS threads are pinned to 1 (they do not matter for the C code; they do for the
Python figure).

Usage: ``python benchmarks/bench_export.py [--out out/bench_export.json] [--quick]``.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from homdisc_cli.export import generate, plant_tables  # noqa: E402
from homdisc_cli.export.verify import (  # noqa: E402
    bench_harness,
    compile_c,
    find_compiler,
    reference_scheme,
    typical_states,
    verification_states,
)
from homdisc_cli.spec.config import load_spec  # noqa: E402
from homdisc_cli.synthesis.design import design_controller  # noqa: E402

TARGETS_NS = {3: 500.0, 6: 2000.0}  # issue 12: n = 3 <= 0.5 µs, n = 6 <= 2 µs per call


def _loadavg():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def chain(n: int):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def python_one_call(pt, X, repeats: int) -> dict:
    """Seconds per ConsistentScheme.control call over the states X (min/median/max)."""
    ref = reference_scheme(pt, "consistent")
    for x in X[:50]:
        ref.control(x)
    vals = []
    for _ in range(repeats):
        t0 = time.process_time()
        for x in X:
            ref.control(x)
        vals.append((time.process_time() - t0) / len(X) * 1e9)
    vals.sort()
    return {"min": vals[0], "median": statistics.median(vals), "max": vals[-1]}


def bench_case(label: str, pt, cc: str, quick: bool) -> dict:
    gen = generate(pt, "bench", "consistent", "double")
    with tempfile.TemporaryDirectory(prefix="homdisc-bench-") as tmp:
        b = compile_c(gen, Path(tmp), cc, shared=False)
        Xt = typical_states(pt, count=500 if quick else 2000)
        Xf = verification_states(pt, count=500 if quick else 2000)
        reps = 2 if quick else 7
        secs = 0.05 if quick else 0.3
        typ = bench_harness(b["exe"], Xt, seconds=secs, repeats=reps)
        full = bench_harness(b["exe"], Xf, seconds=secs, repeats=reps)
    py = python_one_call(pt, Xt[: (100 if quick else 1000)], 2 if quick else 3)
    return {
        "case": label, "n": pt.n, "h": pt.h, "cflags": b["cflags"], "compiler": b["cc"],
        "c_ns_per_call_typical": typ, "c_ns_per_call_full_range": full,
        "python_ns_per_call_typical": py,
        "speedup_vs_python": py["median"] / typ["median"],
        "target_ns": TARGETS_NS.get(pt.n),
        "meets_target": (typ["median"] <= TARGETS_NS[pt.n]) if pt.n in TARGETS_NS else None,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", "-o", default=str(ROOT / "out" / "bench_export.json"))
    ap.add_argument("--quick", action="store_true", help="small sizes (a smoke test)")
    args = ap.parse_args(argv)
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover
        pass
    cc = find_compiler()
    if cc is None:
        print("bench_export: skipped: no C compiler (set CC or install cc)")
        return 0
    load0 = _loadavg()
    t0 = time.perf_counter()
    spec = load_spec(ROOT / "configs" / "paper_si_ft.yaml")
    cases = [bench_case("paper-si-ft (n=3, mu=-0.25, h=0.05)", plant_tables(spec), cc,
                        args.quick)]
    A6, B6 = chain(6)
    d6 = design_controller(A6, B6, -0.2, 1.0)
    cases.append(bench_case("chain n=6 (mu=-0.2, SDP, h=0.05)",
                            plant_tables(design=d6, h=0.05), cc, args.quick))
    result = {
        "machine": {"python": platform.python_version(), "platform": platform.platform(),
                    "cpus": os.cpu_count(), "loadavg_1_5_15": load0,
                    "loadavg_end": _loadavg()},
        "quick": args.quick, "cases": cases, "total_time_s": time.perf_counter() - t0,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out)
    print("generated C consistent controller (ns per call, median [min, max]):")
    for c in cases:
        t, f, p = (c["c_ns_per_call_typical"], c["c_ns_per_call_full_range"],
                   c["python_ns_per_call_typical"])
        tgt = c["target_ns"]
        print(f"  {c['case']}: C {t['median']:.0f} [{t['min']:.0f}, {t['max']:.0f}] "
              f"(‖x‖ 1e-3..1e3), {f['median']:.0f} (1e-300..1e300); Python "
              f"{p['median'] / 1e3:.1f} µs; {c['speedup_vs_python']:.0f}× faster; target "
              f"{tgt:.0f} ns: {'met' if c['meets_target'] else 'NOT met'}")
    print(f"  load average at start {load0} (2 cores shared: expect noise)")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
