"""Compile the generated C and check it against the Python reference.

- :func:`find_compiler`: the system C compiler (``$CC`` or ``cc``), or None;
- :func:`compile_c`: build the harness (and a shared library for ctypes) with
  ``-std=c99 -Wall -Wextra -pedantic -Werror -O2``;
- :func:`verification_states`: ≥ 1e4 states spread log-uniformly over ‖x‖ from 1e-300 to
  1e300 (per block, independently), plus 0, axis-aligned states and zero blocks;
- :func:`compare`: the harness's u against the reference scheme's ``control`` (the
  Python single-state path), element by element;
- :func:`closed_loop`: the compiled controller (ctypes) inside
  :func:`homdisc_cli.simulation.simulate.simulate` against the reference scheme on the spec's run;
- :func:`verify_export`: all of it, with the timing of the harness (ns per call).

This module runs subprocesses and writes only to a temporary directory.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core import constants
from ..errors import CompileError, HomdiscError

__all__ = [
    "CFLAGS",
    "STRICT_CFLAGS",
    "flush_subnormal",
    "TOL_DOUBLE",
    "TOL_SINGLE",
    "COND_FACTOR",
    "find_compiler",
    "compile_c",
    "verification_states",
    "reference_scheme",
    "run_harness",
    "compare",
    "closed_loop",
    "bench_harness",
    "verify_export",
    "VerifyReport",
]

CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2")
#: required element-wise relative agreement with the Python reference
TOL_DOUBLE = 1e-12
#: one nanosecond in seconds
NS = 1e-9
TOL_SINGLE = 1e-3
#: per state the tolerance is at least COND_FACTOR·ε·κ (κ: :func:`cancellation_factors`):
#: each of the C code and the Python reference is within 16·ε·κ of the exact value (the
#: bound tests/test_general_plant.py checks against ball arithmetic), so their difference
#: within twice that
COND_FACTOR = 32.0
#: the smallest positive normal double (the C flushes |u_i| below it to 0)
DBL_MIN = constants.TINY
#: the flag set the generated C is clean under for every shipped config and both
#: precisions (checked by the tests; ``--verify`` compiles with :data:`CFLAGS`)
STRICT_CFLAGS = ("-std=c99", "-Wall", "-Wextra", "-pedantic", "-Wconversion", "-Wshadow",
                 "-Wfloat-equal", "-Wdouble-promotion", "-Werror")


def find_compiler() -> str | None:
    """``$CC`` if set and found, else ``cc`` on PATH, else None."""
    for c in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if c and shutil.which(c):
            return shutil.which(c)
    return None


def compile_c(gen, workdir: Path, cc: str | None = None, shared: bool = True) -> dict:
    """Write the generated files to ``workdir`` and build ``<prefix>_test`` (and
    ``lib<prefix>.so`` when ``shared``). Returns paths and the compiler's warnings (none
    expected: -Werror).

    Parameters
    ----------
    gen : Generated
        The generated files.
    workdir : Path
        Where to write and build them.
    cc : str, optional
        The C compiler (default: :func:`find_compiler`).
    shared : bool, optional
        Also build the shared library used by the closed-loop check.
    """
    cc = cc or find_compiler()
    if cc is None:
        raise CompileError("no C compiler found (set CC or install cc)")
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    for name, text in gen.files.items():
        (workdir / name).write_text(text)
    p = gen.prefix
    exe = workdir / f"{p}_test"
    cmds = [[cc, *CFLAGS, f"{p}.c", f"{p}_test.c", "-o", exe.name, "-lm"]]
    lib = None
    if shared:
        lib = workdir / f"lib{p}.so"
        cmds.append([cc, *CFLAGS, "-shared", "-fPIC", f"{p}.c", "-o", lib.name, "-lm"])
    for cmd in cmds:
        r = subprocess.run(cmd, cwd=workdir, capture_output=True, text=True)
        if r.returncode != 0 or r.stderr.strip():
            raise CompileError(f"{' '.join(cmd)} failed:\n{r.stderr.strip()}")
    return {"exe": exe, "lib": lib, "cc": cc, "cflags": " ".join(CFLAGS)}


# ----------------------------------------------------------------------------- states
def verification_states(pt, count: int = 10000, seed: int = 20261214,
                        lo: float = -300.0, hi: float = 300.0) -> np.ndarray:
    """(N, n) states: per block a random direction (unit max-norm) times 10^e with e
    uniform in [lo, hi]; then x = 0, each block alone zero, axis-aligned states at a few
    scales, and the first rows at exactly ±1e±300.

    Parameters
    ----------
    pt : PlantTables
        The tables of the plant.
    count : int, optional
        Number of states.
    seed : int, optional
        Seed of the draw.
    lo, hi : float, optional
        Range of log10 ‖x‖ per block.
    """
    rng = np.random.default_rng(seed)
    X = np.zeros((count, pt.n))
    for b in pt.blocks:
        sl = slice(b.offset, b.offset + b.n)
        v = rng.normal(size=(count, b.n))
        v /= np.abs(v).max(axis=1, keepdims=True)
        e = rng.uniform(lo, hi, size=count)
        e[:4] = [lo, hi, lo, hi]
        X[:, sl] = v * 10.0 ** e[:, None]
    extra = [np.zeros(pt.n)]
    for b in pt.blocks:  # one block zero, others at scale 1
        if pt.multi:
            x = rng.normal(size=pt.n)
            x[b.offset:b.offset + b.n] = 0.0
            extra.append(x)
    for e in (-300, -100, -10, 0, 10, 100, 300):
        for i in range(pt.n):
            x = np.zeros(pt.n)
            x[i] = (-1.0) ** i * 10.0 ** e
            extra.append(x)
    return np.vstack([np.array(extra), X])


def reference_scheme(pt, scheme: str):
    """The Python reference of the exported controller (same design objects).

    Parameters
    ----------
    pt : PlantTables
        The tables of the plant.
    scheme : str
        The exported scheme.
    """
    from ..schemes.sampling import make_scheme

    if pt.multi:
        from ..schemes.multi import make_multi_scheme

        return make_multi_scheme(scheme, pt.reference, pt.h)
    return make_scheme(scheme, pt.reference, pt.h)


def _reference_u(ref, X) -> np.ndarray:
    U = np.full((X.shape[0], ref_m(ref)), np.nan)
    with np.errstate(all="ignore"):
        for k, x in enumerate(X):
            try:
                U[k] = np.asarray(ref.control(x), dtype=float).reshape(-1)
            except (OverflowError, ValueError, HomdiscError):
                pass
    return U


def cancellation_factors(pt, scheme: str, X: np.ndarray) -> np.ndarray | None:
    """Per state, the condition factor κ = κ_f·(1 + |s|λ_max) of the direct consistent
    formula, κ_f = (|e_nᵀW_h⁻¹||Q_{nh}x| + |e_nᵀW_h⁻¹A_hⁿ||x|)/|u| (componentwise absolute
    values) and s = ln‖x‖_d, for a single-input plant whose A is not nilpotent (None
    otherwise). There the cancellation-free quadrature form of the chain case does not
    apply: any double-precision evaluation of this formula, the Python reference's
    included, is accurate to about ε·κ (κ_f from the subtraction, |s|λ_max from the
    rounding of s that the dilation turns into relative errors)."""
    d = pt.reference
    if pt.multi or scheme != "consistent" or getattr(d, "nilpotent", True):
        return None
    from ..schemes.sampling import Sampler

    S = Sampler(d, pt.h)
    lam = float(np.max(np.abs(np.real(d.dil.lam))))
    X = np.asarray(X, dtype=float)
    with np.errstate(all="ignore"):
        s, y = d.dil.lognorm(X, return_projection=True)  # once for the flow and for κ
        qx = S.flow.advance_from(S.tau, s, y, X)  # Q_{nh}(‖x‖_d)x, batched (Sampler.Qx)
        u = np.abs(qx @ S.wn - X @ S.wnAhn)
        ab = np.abs(qx) @ np.abs(S.wn) + np.abs(X) @ np.abs(S.wnAhn)
        ok = (u > 0) & np.isfinite(u) & np.isfinite(ab)
        kap = np.where(ok, np.maximum(1.0, ab / np.where(ok, u, 1.0))
                       * (1.0 + np.abs(s) * lam), np.inf)
    kap[~np.any(X, axis=1)] = 1.0
    return kap


def ref_m(ref) -> int:
    md = getattr(ref, "md", None)
    return md.m if md is not None else ref.design.m


def _states_file(X: np.ndarray) -> str:
    """A temporary file with one state per line (exact decimal text of each double), for
    the harness; the caller removes it."""
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as f:
        for x in X:
            f.write(" ".join(repr(float(v)) for v in x) + "\n")
        return f.name


def run_harness(exe: Path, X: np.ndarray, m: int) -> dict:
    """Run the harness on the states X; returns status (N,), u (N, m), iters, path.

    Parameters
    ----------
    exe : Path
        The compiled harness.
    X : ndarray
        (N, n) states.
    m : int
        Number of inputs.
    """
    name = _states_file(X)
    try:
        r = subprocess.run([str(exe), name], capture_output=True, text=True, check=True)
    finally:
        os.unlink(name)
    rows = [line.split() for line in r.stdout.splitlines()]
    A = np.array([[float(v) for v in row] for row in rows])
    return {"status": A[:, 0].astype(int), "u": A[:, 1:1 + m],
            "iters": A[:, 1 + m:1 + 2 * m].astype(int), "path": A[:, 1 + 2 * m:].astype(int)}


def flush_subnormal(U: np.ndarray) -> np.ndarray:
    """U with every entry of magnitude below the smallest normal double set to 0 (what the
    generated C returns there; NaN and ±inf stay).

    Parameters
    ----------
    U : ndarray
        Inputs.
    """
    U = np.array(U, dtype=float)
    with np.errstate(invalid="ignore"):
        U[np.abs(U) < DBL_MIN] = 0.0
    return U


def _working_eps(precision: str) -> float:
    """Unit roundoff of the generated code's working precision."""
    return float(np.finfo(np.float32 if precision == "single" else np.float64).eps)


def compare(out: dict, U_ref: np.ndarray, X: np.ndarray, kappa: np.ndarray | None = None,
            tol: float = TOL_DOUBLE, eps: float | None = None) -> dict:
    """Element-wise relative error |u_C − u_py| / max(|u_py|, DBL_MIN) over the states where
    the C status is OK and the reference is finite (below the smallest normal double,
    2.2e-308, a result has fewer significant bits: there the error counts relative to
    DBL_MIN). With ``kappa`` (:func:`cancellation_factors`) a state's tolerance is
    max(tol, COND_FACTOR·ε·κ): the states where that exceeds ``tol`` (the formula is
    accurate only to its conditioning there) are counted as ``ill_conditioned`` (with the
    smallest ‖x‖ among them) and compared with their wider tolerance; ``max_error_ratio``
    is the largest error over its state's tolerance (≤ 1 passes). The C code
    returns a component below the smallest normal double as exactly 0 (flush to zero), so
    the reference is flushed the same way before the comparison.

    Parameters
    ----------
    out : dict
        What :func:`run_harness` returned.
    U_ref : ndarray
        (N, m) inputs of the Python reference.
    X : ndarray
        (N, n) states.
    kappa : ndarray, optional
        Condition factor of the evaluation at each state (the tolerance there is at least
        COND_FACTOR·ε·κ; inf: not compared).
    tol : float, optional
        Relative tolerance.
    eps : float, optional
        Unit roundoff of the working precision (default: double's).
    """
    st, U = out["status"], out["u"]
    U_ref = flush_subnormal(U_ref)
    fin_ref = np.all(np.isfinite(U_ref), axis=1)
    ok = (st == 0) & fin_ref
    ill = np.zeros(X.shape[0], dtype=bool)
    tol_row = np.full(X.shape[0], float(tol))
    if kappa is not None:
        e = float(np.finfo(float).eps) if eps is None else float(eps)
        tol_row = np.maximum(tol_row, COND_FACTOR * e * np.asarray(kappa, dtype=float))
        ill = ok & (tol_row > tol)
        ok = ok & np.isfinite(tol_row)
    with np.errstate(divide="ignore", invalid="ignore"):
        den = np.maximum(np.abs(U_ref), DBL_MIN)
        diff = np.abs(U - U_ref)
        rel = np.where(diff == 0, 0.0, diff / den)
    rel = np.where(np.isnan(rel), np.inf, rel)
    relmax_row = np.max(rel, axis=1)
    relmax_row[~ok] = 0.0
    ratio_row = relmax_row / tol_row
    flat = ok & ~ill  # compared at the flat tolerance
    worst = int(np.argmax(np.where(flat, relmax_row, 0.0))) if flat.any() else int(
        np.argmax(ratio_row))
    # a C error status is right where the reference itself is not finite
    overflow_ok = int(np.count_nonzero((st == 3) & ~fin_ref))
    mismatch = int(np.count_nonzero((st != 0) & fin_ref)) + int(
        np.count_nonzero((st == 0) & ~fin_ref))
    return {
        "states": int(X.shape[0]),
        "compared": int(np.count_nonzero(ok)),
        "max_rel_error": float(relmax_row[flat].max()) if flat.any() else None,
        "max_error_ratio": float(ratio_row.max()) if ok.any() else None,
        "max_rel_error_ill_conditioned": (float(relmax_row[ill].max()) if ill.any()
                                          else None),
        "worst_state": X[worst].tolist(),
        "overflow_both": overflow_ok,
        "status_mismatch": mismatch,
        "status_counts": {int(k): int(v) for k, v in zip(*np.unique(st, return_counts=True),
                                                           strict=True)},
        "path_counts": {int(k): int(v) for k, v in zip(*np.unique(out["path"],
                                                                   return_counts=True),
                                                         strict=True)},
        "max_newton_iters": int(out["iters"].max()),
        "ill_conditioned": int(np.count_nonzero(ill)),
        "ill_conditioned_min_norm": (float(np.abs(X[ill]).max(axis=1).min())
                                     if ill.any() else None),
        "norm_range": [float(np.abs(X).max(axis=1)[np.abs(X).max(axis=1) > 0].min()),
                       float(np.abs(X).max())],
    }


# ----------------------------------------------------------------------------- closed loop
class CController:
    """The compiled controller as a simulator scheme (ctypes)."""

    exact_flow = False
    stateful = False

    def __init__(self, lib_path: Path, prefix: str, n: int, m: int, name: str):
        self._lib = ctypes.CDLL(str(lib_path))
        self._f = getattr(self._lib, f"{prefix}_control")
        arr = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")
        self._f.argtypes = [arr, arr]
        self._f.restype = ctypes.c_int
        self.n, self.m, self.name = n, m, name
        self.statuses: list[int] = []

    def reset(self):
        self.statuses = []

    def control(self, x):
        x = np.ascontiguousarray(x, dtype=np.float64).reshape(self.n)
        u = np.zeros(self.m)
        self.statuses.append(int(self._f(x, u)))
        return u


def closed_loop(spec, pt, lib_path: Path, prefix: str, scheme: str) -> dict:
    """Simulate the spec's run (x0, t_final, noise) with the C controller and with the
    Python scheme; compare the trajectories and the settling times.

    Parameters
    ----------
    spec : Spec
        The loaded spec (:func:`homdisc_cli.spec.config.load_spec`).
    pt : PlantTables
        The tables of the plant.
    lib_path : Path
        The compiled shared library.
    prefix : str
        Prefix of the generated names.
    scheme : str
        The exported scheme.
    """
    from ..simulation.noise import ROLE_MEASUREMENT, ROLE_PERTURBATION, signal_from_spec
    from ..simulation.simulate import simulate

    sim = spec.simulation
    noise = spec.noise
    pert = signal_from_spec(noise.perturbation if noise else None, ROLE_PERTURBATION)
    meas = signal_from_spec(noise.measurement if noise else None, ROLE_MEASUREMENT)
    A = np.asarray(pt.reference.A, dtype=float)
    B = np.asarray(pt.reference.B, dtype=float)
    kw = dict(perturbation=pert, measurement=meas, settle_tol=sim.settle_tol,
              divergence_bound=sim.divergence_bound)
    x0, T = spec.x0_array(), float(sim.t_final)
    ref = simulate(A, B, pt.h, reference_scheme(pt, scheme), x0, T, **kw)
    cc = CController(lib_path, prefix, pt.n, pt.m, scheme)
    res = simulate(A, B, pt.h, cc, x0, T, **kw)
    K = min(len(ref.t), len(res.t))
    scale = max(float(np.abs(ref.x[:K]).max()), constants.SCALE_FLOOR)
    dev = float(np.abs(res.x[:K] - ref.x[:K]).max() / scale)
    return {
        "steps": int(len(res.t) - 1),
        "settling_time_c": res.metrics.get("settling_time"),
        "settling_time_python": ref.metrics.get("settling_time"),
        "diverged_c": bool(res.metrics.get("diverged")),
        "diverged_python": bool(ref.metrics.get("diverged")),
        "max_state_deviation": dev,  # relative to max |x| of the run
        "nonzero_status": int(sum(1 for s in cc.statuses if s != 0)),
        "same": bool(res.metrics.get("settling_time") == ref.metrics.get("settling_time")
                     and len(res.t) == len(ref.t)
                     and bool(res.metrics.get("diverged")) == bool(ref.metrics.get("diverged"))),
    }


# ----------------------------------------------------------------------------- timing
def bench_harness(exe: Path, X: np.ndarray, seconds: float = 0.3, repeats: int = 5) -> dict:
    """ns per call of the compiled controller over the states X (min/median/max of
    ``repeats`` runs of the harness's --bench loop, each ~``seconds`` of CPU time).

    Parameters
    ----------
    exe : Path
        The compiled harness.
    X : ndarray
        (N, n) states.
    seconds : float, optional
        Time per repeat.
    repeats : int, optional
        Number of repeats.
    """
    name = _states_file(X)
    try:
        def run(reps):
            r = subprocess.run([str(exe), "--bench", name, str(reps)], capture_output=True,
                               text=True, check=True)
            return float(r.stdout.split()[0])

        ns = run(max(1, int(2e4 / len(X))))  # calibrate
        reps = max(1, int(seconds / (ns * NS * len(X))))
        vals = sorted(run(reps) for _ in range(repeats))
    finally:
        os.unlink(name)
    return {"min": vals[0], "median": vals[len(vals) // 2], "max": vals[-1],
            "calls_per_run": reps * len(X)}


def typical_states(pt, count: int = 2000, seed: int = 7) -> np.ndarray:
    """States with ‖x‖ log-uniform in [1e-3, 1e3] (the operating range of a loop)."""
    return verification_states(pt, count=count, seed=seed, lo=-3.0, hi=3.0)[-count:]


# ----------------------------------------------------------------------------- all
@dataclass
class VerifyReport:
    skipped: str | None = None
    compiler: str | None = None
    cflags: str = ""
    precision: str = "double"
    tolerance: float = TOL_DOUBLE
    comparison: dict = field(default_factory=dict)
    closed_loop: dict | None = None
    ns_per_call: dict = field(default_factory=dict)
    passed: bool = False

    def to_dict(self) -> dict:
        return {
            "skipped": self.skipped,
            "compiler": self.compiler,
            "cflags": self.cflags,
            "precision": self.precision,
            "tolerance": self.tolerance,
            "comparison": self.comparison,
            "closed_loop": self.closed_loop,
            "ns_per_call": self.ns_per_call,
            "passed": self.passed,
        }

    def summary_lines(self) -> list[str]:
        if self.skipped:
            return [f"verify: skipped: {self.skipped}"]
        c = self.comparison
        ill = c.get("ill_conditioned") or 0
        err = "-" if c["max_rel_error"] is None else f"{c['max_rel_error']:.3g}"
        lines = [
            f"verify: {c['compared']} of {c['states']} states (‖x‖ from "
            f"{c['norm_range'][0]:.3g} to {c['norm_range'][1]:.3g}, and 0): max relative error "
            f"{err}" + (f" over the {c['compared'] - ill} compared at the tolerance" if ill
                        else "")
            + f" (tolerance {self.tolerance:g}, {self.precision}); "
            f"worst-case Newton iterations {c['max_newton_iters']}",
        ]
        if c["overflow_both"]:
            lines.append(f"verify: {c['overflow_both']} states where u overflows in both "
                         "(status ERR_OVERFLOW)")
        if ill:
            lines.append(
                f"verify: {ill} states (‖x‖ from {c['ill_conditioned_min_norm']:.3g}) compared "
                f"to their conditioning instead, {COND_FACTOR:g}·ε·κ with κ = κ_f·(1 + "
                "|s|λ_max) above the tolerance (A is not nilpotent: the direct consistent "
                "formula's cancellation κ_f and the rounding of s = ln‖x‖_d, which no "
                "double-precision evaluation avoids); the largest error is "
                f"{c['max_error_ratio']:.3g} of its state's tolerance")
        if c["status_mismatch"]:
            lines.append(f"verify: {c['status_mismatch']} states where the C status disagrees "
                         "with the reference")
        t = self.ns_per_call
        lines.append(
            f"verify: {t['typical']['median']:.0f} ns per call (median; min "
            f"{t['typical']['min']:.0f}, max {t['typical']['max']:.0f}) for ‖x‖ in 1e-3..1e3, "
            f"{t['full_range']['median']:.0f} ns over the whole test set ({self.cflags})")
        cl = self.closed_loop
        if cl is not None:
            lines.append(
                f"verify: closed loop ({cl['steps']} samples): settling time C "
                f"{_fmt(cl['settling_time_c'])}, Python {_fmt(cl['settling_time_python'])}; "
                f"max state deviation {cl['max_state_deviation']:.3g} (relative to max|x|)"
            )
        lines.append("verify: " + ("passed" if self.passed else "FAILED"))
        return lines


def _fmt(v) -> str:
    return "none" if v is None else f"{v:g}"


def verify_export(gen, pt, spec=None, count: int = 10000, timing: bool = True,
                  cc: str | None = None) -> VerifyReport:
    """Compile ``gen`` in a temporary directory, compare it with the Python reference on
    ``count`` states (+ special states), run the spec's closed loop, time it.

    Parameters
    ----------
    gen : Generated
        The generated files.
    pt : PlantTables
        The tables of the plant.
    spec : Spec, optional
        The spec (for the closed-loop check).
    count : int, optional
        Number of test states.
    timing : bool, optional
        Measure the time per call.
    cc : str, optional
        The C compiler.
    """
    rep = VerifyReport(precision=gen.precision,
                       tolerance=TOL_SINGLE if gen.precision == "single" else TOL_DOUBLE)
    cc = cc or find_compiler()
    if cc is None:
        rep.skipped = "no C compiler found (set CC, or install cc/gcc/clang)"
        return rep
    with tempfile.TemporaryDirectory(prefix="homdisc-export-") as tmp:
        built = compile_c(gen, Path(tmp), cc)
        rep.compiler, rep.cflags = built["cc"], built["cflags"]
        X = verification_states(pt, count=count)
        out = run_harness(built["exe"], X, pt.m)
        U_ref = _reference_u(reference_scheme(pt, gen.scheme), X)
        rep.comparison = compare(out, U_ref, X, cancellation_factors(pt, gen.scheme, X),
                                 rep.tolerance, _working_eps(gen.precision))
        if spec is not None and spec.simulation is not None:
            rep.closed_loop = closed_loop(spec, pt, built["lib"], gen.prefix, gen.scheme)
        if timing:
            rep.ns_per_call = {
                "typical": bench_harness(built["exe"], typical_states(pt)),
                "full_range": bench_harness(built["exe"], X[:2000], repeats=3),
            }
    c = rep.comparison
    ratio = c["max_error_ratio"]
    rep.passed = bool(
        ratio is not None and ratio <= 1.0 and c["status_mismatch"] == 0
        and (rep.closed_loop is None or rep.closed_loop["same"] or gen.precision == "single")
    )
    return rep

