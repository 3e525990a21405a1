#!/usr/bin/env python
"""homdisc benchmarks (``make bench``): speed of the numeric core against a naive baseline.

Measured (time.perf_counter, warm-up first, median of repeats):

- homogeneous norm throughput on batches of 1e5 states (n = 3 and n = 6);
- the consistent controller ũ_h: one call on one state (``Scheme.control``), and per
  state in a batch of 1e4 (``Scheme.batch``);
- simulating 1e4 sampling steps of the consistent scheme (``simulate.simulate``);
- certification at 200 δ × 2000 v × k_max 10 (``certify.certify_design``);
- SDP design time for integrator chains n = 3..10.

The naive baseline is written here, the way a toolbox does it: the norm by bisection
on s with ``scipy.linalg.expm`` at every evaluation; the consistent control with the
zero-order hold (A_h, B_h), W_h and its inverse recomputed at every call, Q_{nh} from
four ``expm`` and the naive norm. It is timed on a subset and extrapolated per state.
Every naive result is checked against the fast one.

Usage: ``python benchmarks/bench.py [--out out/bench.json] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:  # run from a checkout without installing
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from scipy.linalg import expm  # noqa: E402

from homdisc_cli.config import load_spec  # noqa: E402
from homdisc_cli.design import design_controller  # noqa: E402
from homdisc_cli.sampling import Sampler, make_scheme  # noqa: E402

TARGETS = {
    "norm_rate_n3": 1e6,  # states/s
    "norm_speedup_n3": 1000.0,  # × naive
    "control_one_us": 20.0,  # µs per call
    "certify_s": 5.0,  # s
}


# ----------------------------------------------------------------------------
# timing


def timeit(fn, repeats: int = 5, warmup: int = 1, min_time: float = 0.0,
           warmup_time: float = 0.0) -> dict:
    """Median / min of ``repeats`` runs of fn() (seconds), after ``warmup`` runs (and at
    least ``warmup_time`` seconds of them).

    With ``min_time`` > 0 each run loops fn until at least that long and reports the
    time per call (for microsecond-scale functions).
    """
    t_w = time.perf_counter()
    k = 0
    while k < warmup or time.perf_counter() - t_w < warmup_time:
        fn()
        k += 1
    times, cpu = [], []
    for _ in range(repeats):
        k, t0, c0 = 0, time.perf_counter(), time.process_time()
        while True:
            fn()
            k += 1
            el = time.perf_counter() - t0
            if el >= min_time:
                break
        times.append(el / k)
        cpu.append((time.process_time() - c0) / k)
    return {"median": statistics.median(times), "min": min(times), "max": max(times),
            "repeats": repeats,
            "cpu_median": statistics.median(cpu)}


# ----------------------------------------------------------------------------
# the naive baseline (toolbox style)


def naive_lognorm(x, Gd, P, alpha, beta, tol=1e-12):
    """ln‖x‖_d by bisection on s, expm(-s G_d) evaluated at every step."""
    nx = math.sqrt(float(x @ P @ x))
    if nx == 0:
        return -math.inf
    a, b = math.log(nx) / alpha, math.log(nx) / beta
    lo, hi = min(a, b) - 1e-9, max(a, b) + 1e-9
    while hi - lo > tol * (1.0 + abs(lo)):
        s = 0.5 * (lo + hi)
        y = expm(-s * Gd) @ x
        if float(y @ P @ y) > 1.0:
            lo = s
        else:
            hi = s
    return 0.5 * (lo + hi)


def naive_consistent_u(design, h, x):
    """ũ_h(x) (eq:hom_consist_reduced) recomputing ZOH, W_h, W_h⁻¹, Q_{nh} at every call."""
    A, B, n = design.A, design.B, design.n
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * h)
    Ah, Bh = E[:n, :n], E[:n, n:]
    cols, c = [], Bh
    for _ in range(n):
        cols.append(c)
        c = Ah @ c
    Wh_inv = np.linalg.inv(np.hstack(cols))
    Ahn = np.linalg.matrix_power(Ah, n)
    s = naive_lognorm(x, design.Gd, design.P, design.alpha, design.beta)
    mu, rho, tau, Gd = design.mu, design.rho, n * h, design.Gd
    arg = 1.0 + mu * rho * tau * math.exp(mu * s)
    if arg > 0:
        sh = math.log(arg) / (rho * mu)
        At = A + B @ (design.K0 + design.K) + rho * Gd
        Q = expm(s * Gd) @ expm(-rho * sh * Gd) @ expm(At * sh) @ expm(-s * Gd)
    else:
        Q = np.zeros((n, n))
    return float(Wh_inv[-1] @ (Q - Ahn) @ x)


# ----------------------------------------------------------------------------
# problems


def chain(n: int):
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def paper_design(name: str):
    spec = load_spec(ROOT / "configs" / f"{name}.yaml")
    return design_controller(**spec.design_kwargs()), spec


def random_states(N: int, n: int, seed: int = 0) -> np.ndarray:
    """Random directions with ‖x‖₂ log-uniform in [1e-3, 1e3]."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((N, n))
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    return X * 10.0 ** rng.uniform(-3, 3, size=(N, 1))


# ----------------------------------------------------------------------------
# benchmarks


def bench_norm(design, label: str, N: int, N_naive: int, repeats: int) -> dict:
    dil = design.dil
    X = random_states(N, design.n, seed=1)
    t = timeit(lambda: dil.lognorm(X), repeats=repeats)
    rate = N / t["median"]
    sub = X[:N_naive]
    naive_lognorm(sub[0], design.Gd, design.P, dil.alpha, dil.beta)  # warm-up
    t0 = time.perf_counter()
    s_naive = np.array([naive_lognorm(x, design.Gd, design.P, dil.alpha, dil.beta) for x in sub])
    t_naive = (time.perf_counter() - t0) / N_naive
    s_fast = dil.lognorm(sub)
    err = float(np.max(np.abs(s_fast - s_naive) / (1.0 + np.abs(s_naive))))
    return {
        "case": label, "n": design.n, "N": N, "time_s": t["median"], "time_min_s": t["min"],
        "cpu_time_s": t["cpu_median"], "rate_states_per_s": rate, "naive_per_state_s": t_naive,
        "naive_rate_states_per_s": 1.0 / t_naive, "naive_states_timed": N_naive,
        "speedup": rate * t_naive, "max_rel_diff_vs_naive": err,
    }


def bench_control(design, h: float, label: str, N: int, N_naive: int, repeats: int) -> dict:
    sch = make_scheme("consistent", design, h)
    x = np.array([0.3, -0.7, 0.2] + [0.1] * (design.n - 3))[: design.n]
    t1 = timeit(lambda: sch.control(x), repeats=3 * repeats, min_time=0.2, warmup_time=0.5)
    X = random_states(N, design.n, seed=2)
    tb = timeit(lambda: sch.batch(X), repeats=repeats)
    sub = X[:N_naive]
    naive_consistent_u(design, h, sub[0])  # warm-up
    t0 = time.perf_counter()
    u_naive = np.array([naive_consistent_u(design, h, xi) for xi in sub])
    t_naive = (time.perf_counter() - t0) / N_naive
    u_fast = sch.batch(sub)[:, 0]
    u_one = np.array([sch.control(xi)[0] for xi in sub[:20]])
    scale = np.maximum(1.0, np.abs(u_naive))
    return {
        "case": label, "n": design.n, "h": h,
        "one_call_s": t1["median"], "one_call_min_s": t1["min"],
        "one_call_max_s": t1["max"],
        "one_call_cpu_s": t1["cpu_median"], "batch_N": N, "batch_time_s": tb["median"],
        "batch_per_state_s": tb["median"] / N, "naive_per_call_s": t_naive,
        "naive_calls_timed": N_naive,
        "speedup_one": t_naive / t1["median"], "speedup_batch": t_naive * N / tb["median"],
        "max_rel_diff_vs_naive": float(np.max(np.abs(u_fast - u_naive) / scale)),
        "max_rel_diff_one_vs_batch": float(
            np.max(np.abs(u_one - u_fast[:20]) / np.maximum(1.0, np.abs(u_fast[:20])))
        ),
    }


def bench_simulate(design, spec, steps: int, naive_steps: int, repeats: int) -> dict:
    h = spec.h
    x0 = spec.x0_array()
    t_final = steps * h
    try:
        from homdisc_cli.simulate import simulate

        sch = make_scheme("consistent", design, h)

        def run():
            return simulate(design.A, design.B, h, sch, x0, t_final)

        how = "homdisc_cli.simulate.simulate"
    except ImportError:  # simulator not there: the same ZOH loop by hand
        S = Sampler(design, h)
        sch = make_scheme("consistent", design, h, sampler=S)

        def run():
            x = x0.copy()
            for _ in range(steps):
                x = S.Ah @ x + S.Bh[:, 0] * sch.control(x)[0]
            return x

        how = "ZOH loop over Scheme.control"
    t = timeit(run, repeats=repeats, warmup=1)
    # naive: the same loop with the naive controller, extrapolated per step
    from homdisc_cli.sampling import zoh

    Ah, Bh = zoh(design.A, design.B, h)
    x = x0.copy()
    t0 = time.perf_counter()
    for _ in range(naive_steps):
        x = Ah @ x + Bh[:, 0] * naive_consistent_u(design, h, x)
    t_naive_step = (time.perf_counter() - t0) / naive_steps
    return {
        "case": spec.name, "steps": steps, "h": h, "how": how, "time_s": t["median"],
        "per_step_s": t["median"] / steps, "naive_per_step_s": t_naive_step,
        "naive_steps_timed": naive_steps, "naive_extrapolated_s": t_naive_step * steps,
        "speedup": t_naive_step * steps / t["median"],
    }


def bench_certify(design, h, delta_points, sphere_points, k_max, repeats, naive_step_s) -> dict:
    try:
        from homdisc_cli.certify import certify_design
    except ImportError as e:
        return {"skipped": f"homdisc_cli.certify not available ({e})"}

    def run():
        return certify_design(design, h=h, delta_points=delta_points,
                              sphere_points=sphere_points, k_max=k_max, seed=0)

    t = timeit(run, repeats=repeats, warmup=1)
    res = run()
    d = res.to_dict() if hasattr(res, "to_dict") else res
    steps = delta_points * sphere_points * k_max
    return {
        "delta_points": delta_points, "sphere_points": sphere_points, "k_max": k_max,
        "time_s": t["median"], "trajectory_steps": steps,
        "per_step_s": t["median"] / steps,
        "naive_extrapolated_s": naive_step_s * steps,
        "speedup": naive_step_s * steps / t["median"],
        "verdict": d.get("verdict") if isinstance(d, dict) else None,
    }


def bench_design(ns, mu: float, repeats: int) -> list[dict]:
    A, B = chain(3)
    design_controller(A, B, mu, 1.0)  # warm-up: cvxpy / Clarabel first-call cost
    out = []
    for n in ns:
        A, B = chain(n)
        row = {"n": n, "mu": mu}
        try:
            t = timeit(lambda A=A, B=B: design_controller(A, B, mu, 1.0), repeats=repeats,
                       warmup=0)
            d = design_controller(A, B, mu, 1.0)
            row.update(time_s=t["median"], lmi_residual=d.lmi_residual,
                       x_min_eig=d.x_min_eig, ok=True)
        except Exception as e:  # a failed SDP is a result, not a crash of the benchmark
            row.update(time_s=None, ok=False, error=" ".join(str(e).split()))
        out.append(row)
    return out


# ----------------------------------------------------------------------------
# report


def _loadavg() -> list[float] | None:
    return list(os.getloadavg()) if hasattr(os, "getloadavg") else None


def fmt_t(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.2f} µs"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def target_line(name: str, value: float, target: float, higher_is_better: bool) -> dict:
    met = value >= target if higher_is_better else value <= target
    factor = (value / target) if higher_is_better else (target / value)
    return {"name": name, "value": value, "target": target, "met": bool(met),
            "factor_of_target": factor}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", "-o", default=str(ROOT / "out" / "bench.json"),
                    help="where to write bench.json (default: out/bench.json)")
    ap.add_argument("--quick", action="store_true",
                    help="small sizes (a smoke test; the numbers are not the benchmark)")
    args = ap.parse_args(argv)

    q = args.quick
    N_norm, N_norm_naive = (2000, 20) if q else (100_000, 200)
    N_ctrl, N_ctrl_naive = (500, 5) if q else (10_000, 50)
    steps, naive_steps = (200, 5) if q else (10_000, 100)
    cert = (10, 50, 3) if q else (200, 2000, 10)
    ns = range(3, 6) if q else range(3, 11)
    rep = 2 if q else 5

    t_start = time.perf_counter()
    load_start = _loadavg()
    d3, spec_ft = paper_design("paper_si_ft")
    d_fxt, spec_fxt = paper_design("paper_si_fxt")
    A6, B6 = chain(6)
    d6 = design_controller(A6, B6, -0.2, 1.0)

    print("norm ...", file=sys.stderr, flush=True)
    norm = [bench_norm(d3, "paper-si-ft (n=3, mu=-0.25)", N_norm, N_norm_naive, rep),
            bench_norm(d6, "chain n=6 (mu=-0.2, SDP)", N_norm, N_norm_naive, rep)]
    print("controller ...", file=sys.stderr, flush=True)
    ctrl = [bench_control(d3, spec_ft.h, "paper-si-ft (n=3)", N_ctrl, N_ctrl_naive, rep),
            bench_control(d6, 0.05, "chain n=6", N_ctrl, N_ctrl_naive, rep)]
    print("simulate ...", file=sys.stderr, flush=True)
    sim = bench_simulate(d_fxt, spec_fxt, steps, naive_steps, 3 if not q else 1)
    print("certify ...", file=sys.stderr, flush=True)
    cer = bench_certify(d3, spec_ft.h, *cert, repeats=3 if not q else 1,
                        naive_step_s=ctrl[0]["naive_per_call_s"])
    print("design ...", file=sys.stderr, flush=True)
    des = bench_design(ns, -0.2, 3 if not q else 1)

    targets = [
        target_line("norm n=3 states/s", norm[0]["rate_states_per_s"],
                    TARGETS["norm_rate_n3"], True),
        target_line("norm n=3 speedup vs naive", norm[0]["speedup"],
                    TARGETS["norm_speedup_n3"], True),
        target_line("consistent control, one call (µs)", ctrl[0]["one_call_s"] * 1e6,
                    TARGETS["control_one_us"], False),
    ]
    if "time_s" in cer:
        targets.append(target_line("certify 200×2000×10 (s)", cer["time_s"],
                                   TARGETS["certify_s"], False))
    import scipy

    result = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "scipy": scipy.__version__, "platform": platform.platform(),
                    "cpus": os.cpu_count(),
                    "loadavg_1_5_15": load_start, "loadavg_end": _loadavg()},
        "quick": q, "norm": norm, "control": ctrl, "simulate": sim, "certify": cer,
        "design": des, "targets": targets, "total_time_s": time.perf_counter() - t_start,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out)

    print_table(result)
    print(f"\nwrote {out}")
    return 0


def print_table(r: dict) -> None:
    rows = []
    for b in r["norm"]:
        rows.append((f"norm, {b['case']}, batch {b['N']:.0e}",
                     f"{b['rate_states_per_s']:.3g} states/s "
                     f"(CPU {b['N'] / b['cpu_time_s']:.3g})",
                     f"{b['naive_rate_states_per_s']:.3g} states/s", f"{b['speedup']:.0f}×"))
    for b in r["control"]:
        rows.append((f"consistent u, {b['case']}, one call",
                     f"{fmt_t(b['one_call_s'])} (min {fmt_t(b['one_call_min_s'])}, "
                     f"max {fmt_t(b['one_call_max_s'])})",
                     fmt_t(b["naive_per_call_s"]), f"{b['speedup_one']:.0f}×"))
        rows.append((f"consistent u, {b['case']}, per state in batch {b['batch_N']:.0e}",
                     fmt_t(b["batch_per_state_s"]), fmt_t(b["naive_per_call_s"]),
                     f"{b['speedup_batch']:.0f}×"))
    s = r["simulate"]
    rows.append((f"simulate {s['steps']} steps ({s['case']}, consistent)", fmt_t(s["time_s"]),
                 fmt_t(s["naive_extrapolated_s"]) + " (extrap.)", f"{s['speedup']:.0f}×"))
    c = r["certify"]
    if "time_s" in c:
        rows.append((f"certify {c['delta_points']}δ × {c['sphere_points']}v × k_max "
                     f"{c['k_max']}", fmt_t(c["time_s"]),
                     fmt_t(c["naive_extrapolated_s"]) + " (extrap.)", f"{c['speedup']:.0f}×"))
    else:
        rows.append(("certify", c.get("skipped", "-"), "-", "-"))
    for d in r["design"]:
        rows.append((f"SDP design, chain n={d['n']} (mu={d['mu']})",
                     fmt_t(d["time_s"]) if d["ok"] else "FAILED: " + d["error"][:40], "-", "-"))
    w = [max(len(x[i]) for x in rows + [("benchmark", "homdisc", "naive", "ratio")])
         for i in range(4)]
    line = lambda x: "| " + " | ".join(v.ljust(w[i]) for i, v in enumerate(x)) + " |"  # noqa: E731
    mach = r["machine"]
    la = mach.get("loadavg_1_5_15")
    print(f"python {mach['python']}, numpy {mach['numpy']}, scipy {mach['scipy']}, "
          f"{mach['cpus']} cpus" + (f", load average {la[0]:.2f} at start" if la else "")
          + "; times are wall-clock medians (perf_counter); CPU = process_time")
    print(line(("benchmark", "homdisc", "naive", "ratio")))
    print("|" + "|".join("-" * (k + 2) for k in w) + "|")
    for x in rows:
        print(line(x))
    print()
    for t in r["targets"]:
        status = "met" if t["met"] else "MISSED"
        print(f"target {t['name']}: {t['value']:.4g} vs {t['target']:.4g}: {status} "
              f"({t['factor_of_target']:.2f}× of target)")


if __name__ == "__main__":
    sys.exit(main())
