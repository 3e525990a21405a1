"""Budgets before work: estimate what a command will cost and refuse what is too large.

Every command estimates, from the validated spec and its options and *before
allocating anything*, its peak memory, its run time and the size of the files it
writes. When an estimate exceeds the limit, it raises :class:`BudgetError` (exit 2)
with the estimate and the limit; ``--allow-large`` (``allow_large=True``) skips the
check.

Limits (scaled to the machine):

- memory: :data:`MEMORY_FRACTION` of the physical memory (the smaller of it and
  the currently available memory, at least 256 MiB);
- time: :data:`TIME_LIMIT_S` seconds of estimated single-core computing;
- output files: :data:`DISK_FRACTION` of the free space where they are written
  (and at most :data:`OUTPUT_LIMIT_BYTES`).

The cost models are deliberately simple and err on the large side (constants measured
on a 2020s laptop core; see ``benchmarks/robustness_cases.py``): they exist to refuse
requests that are off by orders of magnitude (``t_final: 1e9``, a 10⁵ × 10⁵ certify
grid, a 300-state SDP), not to predict run times.
"""

from __future__ import annotations

import math
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core import constants as _C
from ..errors import BudgetError

__all__ = [
    "BudgetError",
    "Estimate",
    "check",
    "certify_estimate",
    "design_estimate",
    "limits",
    "simulate_estimate",
]

MEMORY_FRACTION = 0.25
TIME_LIMIT_S = 900.0
DISK_FRACTION = 0.5
OUTPUT_LIMIT_BYTES = 4 * 2**30

# cost constants (seconds, bytes)
_STEP_S = 2e-4  # one sampled step of one scheme (Python loop, small n)
_STEP_N2_S = 2e-8  # ... plus this times n² (matrix products)
_DENSE_POINT_S = 1e-5  # one recorded intersample point
_BYTES_PER_VALUE = 120  # a recorded number: float arrays + CSV text + staged bytes + plot
_CSV_BYTES_PER_VALUE = 25
_FLOP_S = 1e-9  # one dense linear-algebra flop (LAPACK, one core), pessimistic
_THETA_S = 5e-7  # one (δ, v, k, state component) of the certify trajectories. Measured
# (200 × 2000 × 10, one process, first certificate): 4.9e-7 at n = 3 (5.9 s), 4.1e-7 at
# n = 6 (9.8 s); 2.4e-7 warm in `make bench`, which writes estimate / measured
# (budget_estimate_ratio). It was 1e-6: tune refused budgets 2–4× too large
_PLOT_POINTS_S = 2e-6  # matplotlib, per plotted point
_RUN_STEP_S = 5e-6  # one state-step of a Monte Carlo array step (pessimistic: ~1 µs measured)


@dataclass
class Estimate:
    """Estimated cost of one command (``what`` names the dominant part)."""

    memory_bytes: float = 0.0
    time_s: float = 0.0
    output_bytes: float = 0.0
    parts: dict[str, str] = field(default_factory=dict)

    def __add__(self, other: Estimate) -> Estimate:
        return Estimate(max(self.memory_bytes, other.memory_bytes), self.time_s + other.time_s,
                        self.output_bytes + other.output_bytes, {**self.parts, **other.parts})


def _physical_memory() -> int:
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 8 * 2**30
    avail = total
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    return max(min(total, avail), 2**30)


def limits(out_dir: str | Path | None = None) -> dict[str, float]:
    """The limits on this machine: ``memory_bytes``, ``time_s``, ``output_bytes``.

    Parameters
    ----------
    out_dir : str or Path, optional
        Output directory (its free space bounds the output).
    """
    mem = max(MEMORY_FRACTION * _physical_memory(), 256 * 2**20)
    out = float(OUTPUT_LIMIT_BYTES)
    if out_dir is not None:
        p = Path(out_dir).resolve()
        while not p.exists() and p != p.parent:
            p = p.parent
        try:
            out = min(out, DISK_FRACTION * shutil.disk_usage(p).free)
        except OSError:
            pass
    return {"memory_bytes": mem, "time_s": TIME_LIMIT_S, "output_bytes": out}


def _size(b: float) -> str:
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if b >= scale:
            return f"{b / scale:.3g} {unit}"
    return f"{b:.0f} B"


def _dur(s: float) -> str:
    if s >= 86400 * 365:
        return f"{s / (86400 * 365):.3g} years"
    if s >= 86400:
        return f"{s / 86400:.3g} days"
    if s >= 3600:
        return f"{s / 3600:.3g} h"
    if s >= 60:
        return f"{s / 60:.3g} min"
    return f"{s:.3g} s"


def check(est: Estimate, what: str, out_dir: str | Path | None = None,
          allow_large: bool = False) -> Estimate:
    """Raise :class:`BudgetError` if ``est`` exceeds :func:`limits` (unless
    ``allow_large``); returns ``est``.

    Parameters
    ----------
    est : Estimate
        The estimate.
    what : str
        The command or stage (for the message).
    out_dir : str or Path, optional
        Output directory (its free space bounds the output).
    allow_large : bool, optional
        Do not raise.
    """
    if allow_large:
        return est
    lim = limits(out_dir)
    over = []
    if est.memory_bytes > lim["memory_bytes"]:
        over.append(f"about {_size(est.memory_bytes)} of memory (limit "
                    f"{_size(lim['memory_bytes'])})")
    if est.time_s > lim["time_s"]:
        over.append(f"about {_dur(est.time_s)} of computing (limit {_dur(lim['time_s'])})")
    if est.output_bytes > lim["output_bytes"]:
        over.append(f"about {_size(est.output_bytes)} of output files (limit "
                    f"{_size(lim['output_bytes'])})")
    if over:
        detail = "; ".join(f"{k} = {v}" for k, v in est.parts.items())
        raise BudgetError(
            f"{what}: too large: needs {' and '.join(over)}"
            + (f" [{detail}]" if detail else "")
            + "; reduce it, or pass --allow-large to run anyway"
        )
    return est


# ----------------------------------------------------------------------------
# cost models


def where(spec: Any) -> str:
    """``'<file>: '`` of a loaded spec for messages ('' when it has no file)."""
    src = getattr(spec, "source", None)
    return f"{src}: " if isinstance(src, str) and src and src != "<spec>" else ""


def _blocks(spec: Any) -> list[int]:
    return list(spec.block_sizes) if spec.is_multi else [int(spec.n)]


def _given_xy(spec: Any) -> list[bool]:
    if not spec.is_multi:
        return [spec.design.X is not None]
    ov = spec.design.blocks_override or []
    return [i < len(ov) and ov[i] is not None and ov[i].X is not None
            for i in range(len(spec.block_sizes))]


def design_estimate(spec: Any) -> Estimate:
    """The design (Theorem 3): per block, the linear system for G₀ (dimension n² + n,
    solved densely) and, unless X, Y are given, the SDP (about n²/2 unknowns).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    """
    mem, t = 0.0, 0.0
    for ni, given in zip(_blocks(spec), _given_xy(spec), strict=False):
        k = ni * ni + ni
        mem = max(mem, 3 * 8.0 * k * k)
        t += 4 * _FLOP_S * float(k) ** 3
        if not given:
            q = ni * (ni + 1) / 2 + ni
            t += 10 * _FLOP_S * q**3
            mem = max(mem, 16.0 * q * q + 64.0 * ni**4)
    n = int(spec.n)
    return Estimate(mem + 50 * 2**20, t, 4000.0 * n * n, {"states": str(n)})


def simulate_estimate(spec: Any, schemes: list[str], t_final: float, intersample: int,
                      runs: int = 1) -> Estimate:
    """Simulation: ⌈t_final / h⌉ samples per scheme, each recording n + m numbers, plus
    ``intersample`` points of n numbers inside each sample; CSV files and one figure.
    A Monte Carlo study of ``runs`` > 1 adds one (K+1) × runs norm history per scheme and
    ``runs`` array steps per sample (one row per run in runs_<scheme>.csv).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    schemes : list of str
        The schemes run.
    t_final : float
        Horizon in seconds.
    intersample : int
        Extra points recorded per sample.
    runs : int, optional
        Monte Carlo runs.
    """
    n, m = int(spec.n), int(spec.m)
    steps = math.ceil(min(float(t_final) / float(spec.h), _C.HUGE))
    k = max(len(schemes), 1)
    if runs > 1:
        from ..simulation.montecarlo import NOISE_CHUNK
        from ..simulation.simulate import IVP_SUBSTEPS

        N = float(runs)
        exact = sum(1 for s in schemes if s == "continuous")
        mc = Estimate(
            8.0 * (steps + 1) * N * 3 + 8.0 * N * (NOISE_CHUNK * n + 8 * n),
            k * steps * (N * (_RUN_STEP_S + _STEP_N2_S * n * n) + _STEP_S)
            + exact * steps * N * _RUN_STEP_S * 4 * IVP_SUBSTEPS,
            k * N * (n + 8) * _CSV_BYTES_PER_VALUE,
            {"runs": str(runs)},
        )
        return mc + simulate_estimate(spec, schemes, t_final, intersample)
    dense = float(steps) * (intersample + 1) if intersample else 0.0
    values = k * (float(steps + 1) * (n + m) + dense * n)
    t = k * steps * (_STEP_S + _STEP_N2_S * n * n) + k * dense * _DENSE_POINT_S
    t += _PLOT_POINTS_S * k * (float(steps) + dense) * (n + m)
    est = Estimate(values * _BYTES_PER_VALUE, t, values * _CSV_BYTES_PER_VALUE,
                   {"samples": f"{steps:.3g}" if steps >= 1e6 else str(steps),
                    "schemes": str(k)})
    if intersample:
        est.parts["recorded points"] = f"{steps * (intersample + 1):.3g}"
    return est + design_estimate(spec)


def certify_estimate(spec: Any, delta_points: int, sphere_points: int, k_max: int) -> Estimate:
    """Certification: per block, the δ grid (n×n matrices per δ) and the trajectories
    Θ_k(δ, v)v for δ × v × k (computed in chunks of δ rows).

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    delta_points : int
        δ grid points.
    sphere_points : int
        Sphere samples.
    k_max : int
        Largest k.
    """
    from ..certificate.kernel import CHUNK_STATES

    D, V, K = float(delta_points), float(sphere_points) + 1, float(k_max)
    mem, t = 0.0, 0.0
    for ni in _blocks(spec):
        chunk = max(V, min(D * V, float(CHUNK_STATES)))
        mem = max(mem, 8.0 * (12 * D * ni * ni + 24 * ni * chunk + 4 * V * ni + 4 * K * D))
        t += _THETA_S * D * V * K * ni + 40 * _FLOP_S * D * ni**3
    out = 60.0 * D * (K + 2) + 2e5
    return Estimate(mem, t, out, {"delta points": f"{D:.3g}", "sphere points": f"{V - 1:.3g}",
                                  "k_max": f"{K:.3g}"}) + design_estimate(spec)
