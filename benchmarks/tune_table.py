"""Default design vs `tune_design` on integrator chains (issue 10 targets; not a test).

    PYTHONPATH=. python benchmarks/tune_table.py [--budget 180] [--n 2 3 4 5 6 7 8]

For each n and μ (−0.2 with the range [−0.2, −0.02]; 0.1 with [0.02, 0.1] for n ≤ 6)
prints k* and margin (1 − max‖Θ_k* v‖_d) of the default SDP design and of the tuned one
on the default certify grid (200 δ × 2000 sphere points, k_max = 10), the μ reached and
the wall time of each tune. BLAS threads pinned to 1.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from homdisc_cli.tune.search import tune_design  # noqa: E402


def chain(n):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    return A, B


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--budget", type=float, default=180.0)
    ap.add_argument("--n", type=int, nargs="*", default=[2, 3, 4, 5, 6, 7, 8])
    ap.add_argument("--mu", type=float, nargs="*", default=[-0.2, 0.1])
    args = ap.parse_args()
    print("| n | μ (range) | default k* | default margin | tuned μ | tuned k* | tuned margin "
          "| evals | full checks | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for mu in args.mu:
        for n in args.n:
            if mu > 0 and (n > 6 or mu > 1.0 / n):
                continue
            rng = (mu, -0.02) if mu < 0 else (0.02, mu)
            A, B = chain(n)
            t0 = time.perf_counter()
            r = tune_design(A, B, mu, 1.0, mu_range=rng, budget=args.budget)
            wall = time.perf_counter() - t0
            st = r.start

            def f(x):
                return "-" if x is None else f"{x:.3g}"

            print(f"| {n} | {mu} [{rng[0]}, {rng[1]}] | {st['kstar'] or 'none'} | "
                  f"{f(st['margin'])} | {r.mu:.4g} | {r.kstar or 'none'} | {f(r.margin)} | "
                  f"{r.evaluations} | {r.full_checks} | {wall:.0f}"
                  + (" (budget)" if r.stopped_by_budget else ""), flush=True)


if __name__ == "__main__":
    main()
