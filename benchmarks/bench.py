#!/usr/bin/env python
"""homdisc benchmarks (``make bench``): speed of the numeric core against a naive baseline.

Measured (time.perf_counter, warm-up first; every row reports min / median / max of its
repeats), with every BLAS / OpenMP thread pool pinned to one thread (threadpoolctl), so
that the numbers do not swing with the load of a shared machine's other cores:

- homogeneous norm of one 3-vector (public ``Dilation.norm`` and ``hnorm``);
- homogeneous norm throughput on batches of 1e5 states (n = 3 and n = 6);
- the consistent controller ũ_h: one call on one state (``Scheme.control``), and per
  state in a batch of 1e4 (``Scheme.batch``);
- simulating 1e4 sampling steps of the consistent scheme (``simulate.simulate``);
- Monte Carlo: N = 1000 trajectories of the consistent scheme advanced together
  (``montecarlo.simulate_runs``), per state-step, against the single-trajectory step;
- certification at 200 δ × 2000 v × k_max 10 (``certify.certify_design``);
- SDP design time for integrator chains n = 3..10;
- user-level waits: ``certify --verified`` of paper_remark_n2 (the k* = 1 proof, to the
  verdict), and ``tune`` of configs/tune_chain6.yaml (one run: it takes tens of seconds;
  its count of evaluations is the deterministic part).

The naive baseline is written here, the way a toolbox does it: the norm by bisection
on s with ``scipy.linalg.expm`` at every evaluation; the consistent control with the
zero-order hold (A_h, B_h), W_h and its inverse recomputed at every call, Q_{nh} from
four ``expm`` and the naive norm. It is timed on a subset and extrapolated per state.
Every naive result is checked against the fast one.

Reference rows: per-call figures of the HCS Toolbox (Octave ``hnorm_newton`` and
``c_hpc``, and its C++ port's norm), measured elsewhere, not by this run; they are
fixed numbers reported for comparison only.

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

from homdisc_cli.schemes.sampling import Sampler, make_scheme  # noqa: E402
from homdisc_cli.spec.config import load_spec  # noqa: E402
from homdisc_cli.synthesis.design import design_controller  # noqa: E402

TARGETS = {
    "norm_rate_n3": 4e6,  # states/s, batch 1e5
    "norm_one_us": 10.0,  # µs, one 3-vector through Dilation.norm
    "norm_speedup_n3": 1000.0,  # × naive
    "control_one_us": 20.0,  # µs per call
    "simulate_s": 0.2,  # s, 1e4 steps paper_si_fxt consistent
    "montecarlo_state_step_us": 1.0,  # µs per state-step, N = 1000, n = 3
    "tune_chain6_s": 40.0,  # s, one tune of configs/tune_chain6.yaml
    "certify_s": 5.0,  # s
}

#: per-call figures of the HCS Toolbox measured elsewhere (not by this script)
EXTERNAL_REFERENCE = [
    {"what": "HCS Toolbox (Octave) hnorm_newton, one state", "per_call_s": 0.16e-3},
    {"what": "HCS Toolbox (Octave) c_hpc, one control call", "per_call_s": 0.49e-3},
    {"what": "HCS Toolbox C++ port, homogeneous norm of one state", "per_call_s": 15e-6},
]


def _pinned():
    """Context manager pinning every BLAS / OpenMP pool to one thread (threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # not installed: leave the pools alone, say so in the report
        import contextlib

        return contextlib.nullcontext(), False
    return threadpool_limits(limits=1), True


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


def _stats(t: dict, scale: float = 1.0) -> dict:
    """min / median / max of a timeit result, times ``scale``."""
    out = {"min": t["min"] * scale, "median": t["median"] * scale, "max": t["max"] * scale}
    if "cpu_median" in t:  # process CPU time: less sensitive to other processes' load
        out["cpu_median"] = t["cpu_median"] * scale
    return out


def timeit_each(fn, items, repeats: int = 3) -> dict:
    """Per-item time of ``for x in items: fn(x)`` (min / median / max over repeats)."""
    fn(items[0])  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for x in items:
            fn(x)
        times.append((time.perf_counter() - t0) / len(items))
    return {"median": statistics.median(times), "min": min(times), "max": max(times),
            "repeats": repeats}


def bench_norm_one(design, repeats: int) -> dict:
    """One 3-vector through the public Dilation.norm and hnorm."""
    from homdisc_cli.core.dilation import hnorm

    dil = design.dil
    x = np.array([0.3, -0.7, 0.2])
    t = timeit(lambda: dil.norm(x), repeats=3 * repeats, min_time=0.1, warmup_time=0.2)
    th = timeit(lambda: hnorm(x, design.Gd, design.P), repeats=3 * repeats, min_time=0.1,
                warmup_time=0.2)
    tn = timeit_each(lambda v: naive_lognorm(v, design.Gd, design.P, dil.alpha, dil.beta),
                     [x] * 20, repeats=repeats)
    return {"case": "paper-si-ft (n=3)", "norm": _stats(t), "hnorm": _stats(th),
            "naive": _stats(tn), "speedup": tn["median"] / t["median"]}


def bench_norm(design, label: str, N: int, N_naive: int, repeats: int) -> dict:
    dil = design.dil
    X = random_states(N, design.n, seed=1)
    t = timeit(lambda: dil.lognorm(X), repeats=repeats)
    rate = N / t["median"]
    sub = X[:N_naive]
    tn = timeit_each(lambda x: naive_lognorm(x, design.Gd, design.P, dil.alpha, dil.beta),
                     sub, repeats=3)
    t_naive = tn["median"]
    s_naive = np.array([naive_lognorm(x, design.Gd, design.P, dil.alpha, dil.beta) for x in sub])
    s_fast = dil.lognorm(sub)
    err = float(np.max(np.abs(s_fast - s_naive) / (1.0 + np.abs(s_naive))))
    return {
        "case": label, "n": design.n, "N": N, "time_s": t["median"], "time": _stats(t),
        "cpu_time_s": t["cpu_median"], "rate_states_per_s": rate,
        "rate": {"min": N / t["max"], "median": rate, "max": N / t["min"]},
        "naive_per_state_s": t_naive, "naive_per_state": _stats(tn),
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
    tn = timeit_each(lambda xi: naive_consistent_u(design, h, xi), sub, repeats=3)
    t_naive = tn["median"]
    u_naive = np.array([naive_consistent_u(design, h, xi) for xi in sub])
    u_fast = sch.batch(sub)[:, 0]
    u_one = np.array([sch.control(xi)[0] for xi in sub[:20]])
    scale = np.maximum(1.0, np.abs(u_naive))
    return {
        "case": label, "n": design.n, "h": h,
        "one_call_s": t1["median"], "one_call_min_s": t1["min"],
        "one_call_max_s": t1["max"],
        "one_call_cpu_s": t1["cpu_median"], "one_call": _stats(t1), "batch_N": N,
        "batch_time_s": tb["median"], "batch_per_state": _stats(tb, 1.0 / N),
        "batch_per_state_s": tb["median"] / N, "naive_per_call_s": t_naive,
        "naive_per_call": _stats(tn),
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
        from homdisc_cli.simulation.simulate import simulate

        sch = make_scheme("consistent", design, h)

        def run():
            return simulate(design.A, design.B, h, sch, x0, t_final)

        how = "homdisc_cli.simulation.simulate.simulate"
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
    from homdisc_cli.schemes.sampling import zoh

    Ah, Bh = zoh(design.A, design.B, h)

    def naive_run():
        x = x0.copy()
        for _ in range(naive_steps):
            x = Ah @ x + Bh[:, 0] * naive_consistent_u(design, h, x)

    tn = timeit(naive_run, repeats=3, warmup=0)
    t_naive_step = tn["median"] / naive_steps
    return {
        "case": spec.name, "steps": steps, "h": h, "how": how, "time_s": t["median"],
        "time": _stats(t), "naive_per_step": _stats(tn, 1.0 / naive_steps),
        "per_step_s": t["median"] / steps, "naive_per_step_s": t_naive_step,
        "naive_steps_timed": naive_steps, "naive_extrapolated_s": t_naive_step * steps,
        "speedup": t_naive_step * steps / t["median"],
    }


def bench_certify(design, h, delta_points, sphere_points, k_max, repeats, naive_step_s) -> dict:
    try:
        from homdisc_cli.certificate import certify_design
    except ImportError as e:
        return {"skipped": f"homdisc_cli.certificate not available ({e})"}

    def run():
        return certify_design(design, h=h, delta_points=delta_points,
                              sphere_points=sphere_points, k_max=k_max, seed=0)

    t = timeit(run, repeats=repeats, warmup=1)
    res = run()
    d = res.to_dict() if hasattr(res, "to_dict") else res
    steps = delta_points * sphere_points * k_max
    return {
        "delta_points": delta_points, "sphere_points": sphere_points, "k_max": k_max,
        "time_s": t["median"], "time": _stats(t), "trajectory_steps": steps,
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
            row.update(time_s=t["median"], time=_stats(t), lmi_residual=d.lmi_residual,
                       x_min_eig=d.x_min_eig, ok=True)
        except Exception as e:  # a failed SDP is a result, not a crash of the benchmark
            row.update(time_s=None, ok=False, error=" ".join(str(e).split()))
        out.append(row)
    return out


def bench_verified(repeats: int) -> dict:
    """The k* = 1 proof of paper_remark_n2 (python-flint), grid certificate excluded."""
    try:
        from homdisc_cli.verified import verify_design
    except ImportError as e:  # pragma: no cover - the extra is in dev
        return {"skipped": str(e)}
    from homdisc_cli.certificate import certify_design

    d, _ = paper_design("paper_remark_n2")
    c = certify_design(d, delta_points=20, sphere_points=10, k_max=1)
    reps = []

    def run():
        reps.append(verify_design(d, c.radius.value, c.r_star))

    t = timeit(run, repeats=repeats, warmup=0)
    return {"case": "paper-remark-n2", "time": _stats(t), "time_s": t["median"],
            "boxes": reps[-1].boxes, "proven": reps[-1].proven}


def bench_tune(budget: float | None = None) -> dict:
    """One ``tune`` of configs/tune_chain6.yaml (wall time; evaluations are deterministic
    for the seed)."""
    from homdisc_cli.app.tune import compute_tune

    spec = load_spec(ROOT / "configs" / "tune_chain6.yaml")
    t0 = time.perf_counter()
    res = compute_tune(spec, budget)
    wall = time.perf_counter() - t0
    b = res["tune"]["blocks"][0]
    return {"case": spec.name, "wall_s": wall, "certified": bool(res["run"].holds),
            "kstar": b.get("kstar"), "evaluations": b.get("evaluations"),
            "full_checks": b.get("full_checks"), "mu": b.get("mu")}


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


def bench_montecarlo(design, spec, N: int, t_final: float, repeats: int) -> dict:
    """N runs of the consistent scheme from a ball of initial states, per state-step."""
    from homdisc_cli.simulation.montecarlo import draw_x0, simulate_runs

    h = spec.h
    sch = make_scheme("consistent", design, h)
    X0 = draw_x0(spec.x0_array(), N, {"kind": "ball", "radius": 3.0, "seed": 1}, design.dil)
    steps = int(round(t_final / h))

    def run():
        return simulate_runs(design.A, design.B, h, sch, X0, t_final, P=design.P)

    t = timeit(run, repeats=repeats, warmup=1)
    per = 1.0 / (N * steps)
    return {"case": spec.name, "N": N, "steps": steps, "time": _stats(t),
            "per_state_step": _stats(t, per), "per_state_step_s": t["median"] * per}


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

    pin, pinned = _pinned()
    with pin:
        print("norm ...", file=sys.stderr, flush=True)
        one = bench_norm_one(d3, rep)
        norm = [bench_norm(d3, "paper-si-ft (n=3, mu=-0.25)", N_norm, N_norm_naive, rep),
                bench_norm(d6, "chain n=6 (mu=-0.2, SDP)", N_norm, N_norm_naive, rep)]
        print("controller ...", file=sys.stderr, flush=True)
        ctrl = [bench_control(d3, spec_ft.h, "paper-si-ft (n=3)", N_ctrl, N_ctrl_naive, rep),
                bench_control(d6, 0.05, "chain n=6", N_ctrl, N_ctrl_naive, rep)]
        print("simulate ...", file=sys.stderr, flush=True)
        sim = bench_simulate(d_fxt, spec_fxt, steps, naive_steps, 3 if not q else 1)
        print("Monte Carlo ...", file=sys.stderr, flush=True)
        mc = bench_montecarlo(d3, spec_ft, 100 if q else 1000, 8.0, 2 if q else 5)
        print("certify ...", file=sys.stderr, flush=True)
        cer = bench_certify(d3, spec_ft.h, *cert, repeats=3 if not q else 1,
                            naive_step_s=ctrl[0]["naive_per_call_s"])
        if "time_s" in cer:  # how pessimistic the refusal estimate of spec/budget.py is
            from homdisc_cli.spec import budget as _budget
            est = _budget.certify_estimate(spec_ft, *cert).time_s
            cer["budget_estimate_s"] = est
            cer["budget_estimate_ratio"] = est / cer["time_s"]
        print("design ...", file=sys.stderr, flush=True)
        des = bench_design(ns, -0.2, 3 if not q else 1)
        print("verified ...", file=sys.stderr, flush=True)
        ver = bench_verified(1 if q else 3)
        tun = None
        if not q:
            print("tune (tune_chain6) ...", file=sys.stderr, flush=True)
            tun = bench_tune()

    targets = [
        target_line("norm, one 3-vector via Dilation.norm (µs)", one["norm"]["median"] * 1e6,
                    TARGETS["norm_one_us"], False),
        target_line("norm n=3 batch 1e5 (states/s)", norm[0]["rate_states_per_s"],
                    TARGETS["norm_rate_n3"], True),
        target_line("norm n=3 speedup vs naive", norm[0]["speedup"],
                    TARGETS["norm_speedup_n3"], True),
        target_line("consistent control, one call (µs)", ctrl[0]["one_call_s"] * 1e6,
                    TARGETS["control_one_us"], False),
        target_line(f"simulate {steps} steps paper_si_fxt consistent (s)", sim["time_s"],
                    TARGETS["simulate_s"], False),
        target_line("Monte Carlo N=1000 paper_si_ft consistent, per state-step (µs)",
                    mc["per_state_step_s"] * 1e6, TARGETS["montecarlo_state_step_us"], False),
    ]
    if "time_s" in cer:
        targets.append(target_line("certify 200×2000×10 (s)", cer["time_s"],
                                   TARGETS["certify_s"], False))
    if tun is not None:
        targets.append(target_line("tune configs/tune_chain6.yaml (s)", tun["wall_s"],
                                   TARGETS["tune_chain6_s"], False))
    import scipy

    result = {
        "machine": {"python": platform.python_version(), "numpy": np.__version__,
                    "scipy": scipy.__version__, "platform": platform.platform(),
                    "cpus": os.cpu_count(), "threads_pinned_to_1": pinned,
                    "loadavg_1_5_15": load_start, "loadavg_end": _loadavg()},
        "quick": q, "norm_one": one, "norm": norm, "control": ctrl, "simulate": sim,
        "montecarlo": mc, "certify": cer, "verified": ver, "tune": tun, "design": des,
        "external_reference": EXTERNAL_REFERENCE,
        "targets": targets, "total_time_s": time.perf_counter() - t_start,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, out)

    print_table(result)
    print(f"\nwrote {out}")
    return 0


def _mmm(st: dict | None, f=None) -> str:
    """'median (min … max)' of a stats dict, plus the CPU-time median where recorded."""
    f = f or fmt_t
    if not st:
        return "-"
    cpu = f"; CPU {fmt_t(st['cpu_median'])}" if f is fmt_t and "cpu_median" in st else ""
    return f"{f(st['median'])} ({f(st['min'])} … {f(st['max'])}{cpu})"


def print_table(r: dict) -> None:
    rate = lambda v: f"{v:.3g}/s"  # noqa: E731
    rows = []
    o = r.get("norm_one")
    if o:
        rows.append((f"norm, {o['case']}, one 3-vector, Dilation.norm", _mmm(o["norm"]),
                     _mmm(o["naive"]), f"{o['speedup']:.0f}×"))
        rows.append((f"norm, {o['case']}, one 3-vector, hnorm(x, Gd, P)", _mmm(o["hnorm"]),
                     _mmm(o["naive"]), f"{o['naive']['median'] / o['hnorm']['median']:.0f}×"))
    for b in r["norm"]:
        rows.append((f"norm, {b['case']}, batch {b['N']:.0e} (states/s)",
                     _mmm(b["rate"], rate) + f" CPU {b['N'] / b['cpu_time_s']:.3g}/s",
                     rate(b["naive_rate_states_per_s"]), f"{b['speedup']:.0f}×"))
    for b in r["control"]:
        rows.append((f"consistent u, {b['case']}, one call", _mmm(b["one_call"]),
                     _mmm(b["naive_per_call"]), f"{b['speedup_one']:.0f}×"))
        rows.append((f"consistent u, {b['case']}, per state in batch {b['batch_N']:.0e}",
                     _mmm(b["batch_per_state"]), fmt_t(b["naive_per_call_s"]),
                     f"{b['speedup_batch']:.0f}×"))
    s = r["simulate"]
    rows.append((f"simulate {s['steps']} steps ({s['case']}, consistent)", _mmm(s["time"]),
                 fmt_t(s["naive_extrapolated_s"]) + " (extrap.)", f"{s['speedup']:.0f}×"))
    mc = r.get("montecarlo")
    if mc:
        rows.append((f"Monte Carlo {mc['N']} runs × {mc['steps']} steps ({mc['case']}, "
                     "consistent), per state-step", _mmm(mc["per_state_step"]),
                     fmt_t(s["per_step_s"]) + " (1 run, per step)",
                     f"{s['per_step_s'] / mc['per_state_step_s']:.0f}×"))
    c = r["certify"]
    if "time_s" in c:
        rows.append((f"certify {c['delta_points']}δ × {c['sphere_points']}v × k_max "
                     f"{c['k_max']}", _mmm(c["time"]),
                     fmt_t(c["naive_extrapolated_s"]) + " (extrap.)", f"{c['speedup']:.0f}×"))
        if "budget_estimate_s" in c:
            rows.append(("  budget estimate of that certify (refusals)",
                         fmt_t(c["budget_estimate_s"]), "-",
                         f"{c['budget_estimate_ratio']:.2f}× measured"))
    else:
        rows.append(("certify", c.get("skipped", "-"), "-", "-"))
    for d in r["design"]:
        rows.append((f"SDP design, chain n={d['n']} (mu={d['mu']})",
                     _mmm(d.get("time")) if d["ok"] else "FAILED: " + d["error"][:40], "-", "-"))
    v = r.get("verified") or {}
    if "time" in v:
        rows.append((f"certify --verified proof, {v['case']} ({v['boxes']} boxes, "
                     f"{'proven' if v['proven'] else 'NOT proven'})", _mmm(v["time"]), "-", "-"))
    tu = r.get("tune")
    if tu:
        rows.append((f"tune {tu['case']} ({tu['evaluations']} evaluations, "
                     f"{tu['full_checks']} full checks, "
                     f"{'certified' if tu['certified'] else 'NOT certified'})",
                     fmt_t(tu["wall_s"]) + " (one run)", "-", "-"))
    for e in r.get("external_reference", []):
        rows.append((f"reference (external, not measured here): {e['what']}",
                     fmt_t(e["per_call_s"]), "-", "-"))
    head = ("benchmark", "homdisc: median (min … max)", "naive", "ratio")
    w = [max(len(x[i]) for x in rows + [head]) for i in range(4)]
    line = lambda x: "| " + " | ".join(v.ljust(w[i]) for i, v in enumerate(x)) + " |"  # noqa: E731
    mach = r["machine"]
    la = mach.get("loadavg_1_5_15")
    print(f"python {mach['python']}, numpy {mach['numpy']}, scipy {mach['scipy']}, "
          f"{mach['cpus']} cpus" + (f", load average {la[0]:.2f} at start" if la else "")
          + ("; BLAS/OpenMP threads pinned to 1" if mach.get("threads_pinned_to_1")
             else "; threads NOT pinned (threadpoolctl missing)")
          + "; wall-clock (perf_counter)")
    print(line(head))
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
