"""Monte Carlo studies: N sampled-data trajectories advanced together. Numeric only: no I/O.

The plant and the schemes are those of :mod:`homdisc_cli.simulation.simulate`; here the N runs
differ in their initial state (drawn from ``simulation.x0_set``) and/or in their noise
realisation (run i uses :meth:`homdisc_cli.simulation.noise.Signal.for_run`, run 0 being the spec's
own stream), and every sample is one array step over all runs:

    X_{k+1} = X_k A_hᵀ + U_k B_hᵀ + W_k,   U_k = step(X_k + Q_m,k)

with ``step = scheme.batch_stepper()`` (:class:`homdisc_cli.schemes.protocol.Scheme`). Run 0 started
at ``x0`` with the spec's noise is the same trajectory as ``simulate.simulate`` (to
rounding: the batch and single-state evaluations of a scheme are two code paths).

Exact-flow schemes (``continuous``) advance by the exact flow Q_h without noise, by the
RK4 integrator of :func:`homdisc_cli.simulation.simulate.rk4_interval` with noise, when their
``advance`` takes a batch (``vector_advance``); otherwise (the coupled multi-input loop,
which needs an ODE solver per state) trajectory by trajectory.

Divergence is per run: a run whose state leaves the float range or exceeds
``divergence_bound`` stops there (its later samples are NaN in the norm history), the
others go on. Metrics are those of :func:`homdisc_cli.simulation.simulate.norm_metrics`, plus the
time to the unit ball ‖x‖_d ≤ 1, which is xᵀPx ≤ 1 (the unit sphere of the canonical
homogeneous norm is the P-unit sphere).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..core import constants as _C
from ..core.sampled import zoh
from ..errors import SpecError
from ..registry import X0_SET_KINDS, check_name
from ..schemes.protocol import Scheme
from .noise import PerturbationEffect, Signal
from .simulate import IVP_SUBSTEPS, norm_metrics, plant_setup, rk4_interval, simulate

__all__ = ["RunsResult", "simulate_runs", "draw_x0", "PERCENTILES", "X0_SET_KINDS", "MAX_RUNS"]

#: percentiles reported for every distribution and drawn as bands
PERCENTILES = (5, 25, 50, 75, 95)
#: largest number of runs a spec or --runs may ask for (the budget check bounds the cost)
MAX_RUNS = 1_000_000
#: runs drawn per chunk of noise samples (bounds the noise buffer to N·CHUNK·n numbers)
NOISE_CHUNK = 256


@dataclass
class RunsResult:
    """N trajectories of one scheme.

    Parameters
    ----------
    name : str
        The scheme's name.
    h : float
        Sampling period.
    t : ndarray
        (K+1,) sample times.
    x0 : ndarray
        (N, n) initial states.
    norms : ndarray
        (K+1, N) ‖x_k‖₂ of each run (NaN after a run stopped).
    metrics : dict
        (N,) arrays: ``settling_time``, ``time_to_unit_ball`` (NaN = none or not
        applicable), ``final_norm``, ``max_norm``, ``residual_amplitude``, ``max_input``,
        ``diverged`` (bool), ``diverged_at`` (NaN = no).
    """

    name: str
    h: float
    t: np.ndarray
    x0: np.ndarray
    norms: np.ndarray = field(repr=False)
    metrics: dict = field(repr=False)

    @property
    def runs(self) -> int:
        return int(self.x0.shape[0])

    def bands(self, percentiles=PERCENTILES) -> np.ndarray:
        """Percentiles of ‖x_k‖₂ over the runs at every sample; a run that stopped counts
        as larger than every running one (its norm is +inf), so bands never hide it.

        Parameters
        ----------
        percentiles : sequence of float
            In [0, 100].

        Returns
        -------
        ndarray
            (K+1, len(percentiles)); +inf where the percentile falls on a stopped run.
        """
        v = np.where(np.isnan(self.norms), np.inf, self.norms)
        # "nearest": no interpolation arithmetic between +inf values
        return np.percentile(v, list(percentiles), axis=1, method="nearest").T

    def distribution(self, key: str, percentiles=PERCENTILES) -> dict:
        """Summary of one metric over the runs.

        Parameters
        ----------
        key : str
            A key of :attr:`metrics`.
        percentiles : sequence of float
            Reported percentiles.

        Returns
        -------
        dict
            ``count`` (runs where the metric exists), ``min``, ``max``, ``mean`` and
            ``p<q>`` over those runs (None when there are none).
        """
        v = np.asarray(self.metrics[key], dtype=float)
        v = v[np.isfinite(v)]
        out: dict = {"count": int(v.size)}
        if v.size == 0:
            out.update({"min": None, "max": None, "mean": None,
                        **{f"p{q:g}": None for q in percentiles}})
            return out
        out.update({"min": float(v.min()), "max": float(v.max()), "mean": float(v.mean())})
        for q, val in zip(percentiles, np.percentile(v, list(percentiles)), strict=True):
            out[f"p{q:g}"] = float(val)
        return out


def draw_x0(x0, runs: int, x0_set=None, dilation=None) -> np.ndarray:
    """The initial states of a Monte Carlo study; row 0 is the nominal ``x0``.

    Parameters
    ----------
    x0 : array_like
        (n,) nominal initial state.
    runs : int
        Number of runs N ≥ 1.
    x0_set : mapping, optional
        ``{"kind": "box", "lo": [...], "hi": [...], "seed": s}``: runs 1..N−1 uniform in
        the box; ``{"kind": "ball", "radius": R, "seed": s}``: ‖x0‖_d uniform in (0, R]
        and the direction d(−ln‖x0‖_d)x0 uniform on the unit sphere xᵀPx = 1. None: every
        run starts at ``x0`` (the runs then differ in their noise only).
    dilation : Dilation, optional
        Needed for ``ball`` (its P and d(s)).

    Returns
    -------
    ndarray
        (N, n).

    Raises
    ------
    SpecError
        An unknown kind, a box of the wrong length or with lo > hi, a ball without a
        single homogeneous norm.
    """
    x0 = np.asarray(x0, dtype=float).reshape(-1)
    n, N = x0.size, int(runs)
    X = np.repeat(x0[None, :], N, axis=0)
    if x0_set is None or N == 1:
        return X
    kind = x0_set.get("kind")
    rng = np.random.default_rng(np.random.SeedSequence(int(x0_set.get("seed") or 0),
                                                       spawn_key=(2,)))
    if kind == "box":
        lo = np.asarray(x0_set["lo"], dtype=float).reshape(-1)
        hi = np.asarray(x0_set["hi"], dtype=float).reshape(-1)
        if lo.size != n or hi.size != n:
            raise SpecError(f"simulation.x0_set: lo and hi must have length n = {n}")
        if np.any(lo > hi):
            raise SpecError("simulation.x0_set: lo must be <= hi componentwise")
        X[1:] = lo + (hi - lo) * rng.random((N - 1, n))
        return X
    if kind == "ball":
        if dilation is None:
            raise SpecError("simulation.x0_set: kind ball needs one homogeneous norm (a "
                            "single-input plant); use kind box")
        R = float(x0_set["radius"])
        Pc = np.linalg.cholesky(dilation.P)  # P = L Lᵀ: v = L⁻ᵀ g/|g| has vᵀPv = 1
        g = rng.standard_normal((N - 1, n))
        g /= np.linalg.norm(g, axis=1, keepdims=True)
        v = np.linalg.solve(Pc.T, g.T).T
        r = R * (1.0 - rng.random(N - 1))  # (0, R]
        X[1:] = dilation.apply(np.log(r), v)
        return X
    check_name(kind, X0_SET_KINDS, "kind", field="simulation.x0_set.kind")
    raise SpecError(f"simulation.x0_set.kind: {kind!r}")  # not reached: check_name raised


class _Noise:
    """Per-run held noise drawn in chunks of samples from each run's own stream, so the
    values equal ``signal.for_run(i).sequence(K, p, h)`` without an (N, K, p) buffer."""

    def __init__(self, signal: Signal, runs: int, p: int, K: int, h: float):
        self.sig, self.N, self.p, self.K, self.h = signal, runs, p, K, h
        self.gens = [signal.for_run(i).rng() for i in range(runs)] if signal.held else None
        self.k0, self.buf = 0, None
        if not signal.held:
            self.all = signal.sequence(K, p, h)  # the same sinusoid for every run

    def at(self, k: int) -> np.ndarray:
        """(N, p) values at sample k (k increasing)."""
        if not self.sig.held:
            return np.broadcast_to(self.all[k], (self.N, self.p))
        if self.buf is None or k >= self.k0 + self.buf.shape[1]:
            self.k0 = k
            c = min(NOISE_CHUNK, self.K - k)
            s = self.sig
            if s.kind == "uniform":
                rows = [g.uniform(-s.amplitude, s.amplitude, size=(c, self.p))
                        for g in self.gens]
            else:
                cl = s.clip_value
                rows = [np.clip(g.normal(0.0, s.std, size=(c, self.p)), -cl, cl)
                        for g in self.gens]
            self.buf = np.stack(rows)  # (N, c, p)
        return self.buf[:, k - self.k0]


def simulate_runs(
    A,
    B,
    h: float,
    scheme: Scheme,
    X0,
    t_final: float,
    perturbation: Signal | None = None,
    measurement: Signal | None = None,
    settle_tol: float = _C.SETTLE_TOL,
    divergence_bound: float = _C.DIVERGENCE_BOUND,
    channel=None,
    P=None,
    progress=None,
) -> RunsResult:
    """Simulate N runs of ``scheme`` together (see the module docstring).

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    B : array_like
        (n, m) input matrix.
    h : float
        Sampling period.
    scheme : Scheme
        The controller.
    X0 : array_like
        (N, n) initial states.
    t_final : float
        Horizon.
    perturbation : Signal, optional
        Additive perturbation q_p; run i uses ``perturbation.for_run(i)``.
    measurement : Signal, optional
        Measurement noise q_m; run i uses ``measurement.for_run(i)``.
    settle_tol : float
        Threshold of the settling time.
    divergence_bound : float
        A run stops when ‖x‖₂ exceeds it.
    channel : array_like, optional
        E (n×p), where the perturbation enters (None: every state).
    P : array_like, optional
        (n, n) P of the homogeneous norm, for the time to ‖x‖_d ≤ 1 (None: not reported).
    progress : callable, optional
        ``progress(k, K)``, called about a hundred times.

    Returns
    -------
    RunsResult
    """
    A, B, h, K, t, perturbation, measurement, E = plant_setup(
        A, B, h, t_final, perturbation, measurement, channel)
    n = A.shape[0]
    X = np.array(X0, dtype=float).reshape(-1, n)
    N = X.shape[0]
    scheme.reset()
    if scheme.exact_flow and not getattr(scheme, "vector_advance", False):
        return _per_run(A, B, h, scheme, X, t_final, perturbation, measurement, settle_tol,
                        divergence_bound, E, P, t, progress)
    norms = np.full((K + 1, N), np.nan)
    inside = None if P is None else np.full(N, -1, dtype=np.int64)  # first k in the ball
    Pm = None if P is None else np.asarray(P, dtype=float)
    alive = np.ones(N, dtype=bool)
    div_at = np.full(N, np.nan)
    max_u = np.full(N, -np.inf)
    # (as simulate: the square may be inf for a bound beyond 1e154; then only finiteness)
    bound2 = float(divergence_bound) * float(divergence_bound)
    meas = None if measurement is None else _Noise(measurement, N, n, K + 1, h)
    p = n if E is None else E.shape[1]
    pert = None if perturbation is None else _Noise(perturbation, N, p, K, h)
    Gh = None
    pdir = np.ones(n) if E is None else E @ np.ones(E.shape[1])
    if perturbation is not None:
        pe = PerturbationEffect(A, perturbation, h, (), direction=pdir)
        if perturbation.held:
            Gh = pe.G[0] if E is None else pe.G[0] @ E
        else:
            w_sin = pe.effects(None, t[:K])[:, 0]  # (K, n), the same for every run
    Ah, Bh = zoh(A, B, h)
    AhT, BhT = Ah.T.copy(), Bh.T.copy()
    step = scheme.batch_stepper()
    exact = bool(scheme.exact_flow)
    M = IVP_SUBSTEPS
    stride = max(1, K // 100)

    state = {"all_alive": True, "pending": inside is not None}

    def record(k, Xk):
        nonlocal alive
        with np.errstate(over="ignore", invalid="ignore"):
            vv = np.einsum("ij,ij->i", Xk, Xk)
        ok = vv <= bound2 if bound2 < math.inf else vv < math.inf  # False for inf / NaN
        if state["all_alive"] and ok.all():
            np.sqrt(vv, out=norms[k])
            bad = None
        else:
            bad = alive & ~ok
        if bad is not None and np.any(bad):
            # exact, overflow-safe look at the few rows that may have left the bound
            from ..core.linalg import norm2

            with np.errstate(all="ignore"):
                exact_n = norm2(Xk[bad], axis=1)
            stop = ~np.isfinite(exact_n) | (exact_n > divergence_bound)
            rows = np.flatnonzero(bad)
            keep = rows[~stop]
            ok[keep] = True
            vv[keep] = exact_n[~stop] ** 2
            gone = rows[stop]
            # a finite state beyond the bound is recorded (as in simulate); a non-finite
            # one is not
            fin = np.isfinite(exact_n[stop])
            norms[k, gone[fin]] = exact_n[stop][fin]
            div_at[gone] = t[k]
            alive[gone] = False
            state["all_alive"] = False
        if bad is not None:
            with np.errstate(invalid="ignore"):
                norms[k, alive] = np.sqrt(vv[alive])
        if state["pending"]:
            with np.errstate(all="ignore"):
                q = np.einsum("ij,ij->i", Xk @ Pm, Xk)
            out = inside < 0
            if not state["all_alive"]:
                out &= alive
            inside[out & (q <= 1.0)] = k
            out &= ~(q <= 1.0)
            state["pending"] = bool(out.any())

    record(0, X)
    with np.errstate(all="ignore"):
        for k in range(K):
            if progress is not None and k % stride == 0:
                progress(k, K)
            if not state["all_alive"] and not np.any(alive):
                break
            Xm = X if meas is None else X + meas.at(k)
            if exact:  # the recorded input of the sampling-free loop: u(x_k + q_m)
                Ua = np.abs(step(Xm)).max(axis=1)
                upd = alive & np.isfinite(Ua)
                max_u[upd] = np.maximum(max_u[upd], Ua[upd])
            if exact and pert is None and meas is None:
                Xn = scheme.advance(h, X)
            elif exact:
                qm = None if meas is None or not measurement.held else meas.at(k)
                qp = None
                if pert is not None and perturbation.held:
                    qp = pert.at(k) if E is None else pert.at(k) @ E.T

                def rhs(tt, Y, qm=qm, qp=qp):
                    if meas is not None:
                        Y_in = Y + (qm if qm is not None else measurement.sinusoid_at(tt, n))
                    else:
                        Y_in = Y
                    dY = Y @ A.T + step(Y_in) @ B.T
                    if qp is not None:
                        dY = dY + qp
                    elif pert is not None:
                        dY = dY + perturbation.sinusoid_at(tt, 1)[..., 0] * pdir
                    return dY

                Xn, _ = rk4_interval(rhs, X, t[k], (t[k + 1] - t[k]) / M, M)
            else:
                U = step(Xm)
                Ua = np.abs(U).max(axis=1) if U.shape[1] > 1 else np.abs(U[:, 0])
                # (a sum that overflows only takes the masked branch)
                if state["all_alive"] and math.isfinite(Ua.sum()):
                    np.maximum(max_u, Ua, out=max_u)
                else:
                    upd = alive & np.isfinite(Ua)
                    max_u[upd] = np.maximum(max_u[upd], Ua[upd])
                Xn = X @ AhT
                Xn += U @ BhT if U.shape[1] > 1 else U * BhT  # (one input: the outer product)
                if pert is not None:
                    Xn += pert.at(k) @ Gh.T if perturbation.held else w_sin[k]
            if not state["all_alive"]:
                Xn[~alive] = X[~alive]
            record(k + 1, Xn)
            if not state["all_alive"]:
                X = np.where(alive[:, None], Xn, X)
            else:
                X = Xn
    if progress is not None:
        progress(K, K)
    diverged = ~alive
    m = norm_metrics(t, norms, t_final, settle_tol, diverged)
    m.pop("last")
    m["diverged"] = diverged
    m["diverged_at"] = div_at
    tub = np.full(N, np.nan)
    if inside is not None:
        tub[inside >= 0] = t[inside[inside >= 0]]
    m["time_to_unit_ball"] = tub
    m["max_input"] = np.where(np.isfinite(max_u), max_u, np.nan)
    return RunsResult(name=scheme.name, h=h, t=t, x0=np.array(X0, dtype=float).reshape(N, n),
                      norms=norms, metrics=m)


def _per_run(A, B, h, scheme, X0, t_final, pert, meas, tol, bound, E, P, t, progress):
    """Run by run with :func:`homdisc_cli.simulation.simulate.simulate` (schemes whose exact flow
    takes one state at a time)."""
    N = X0.shape[0]
    K = len(t) - 1
    norms = np.full((K + 1, N), np.nan)
    diverged = np.zeros(N, dtype=bool)
    div_at = np.full(N, np.nan)
    tub = np.full(N, np.nan)
    max_u = np.full(N, np.nan)
    for i in range(N):
        if progress is not None:
            progress(int(i * K / N), K)
        r = simulate(A, B, h, scheme, X0[i], t_final,
                     perturbation=None if pert is None else pert.for_run(i),
                     measurement=None if meas is None else meas.for_run(i),
                     settle_tol=tol, divergence_bound=bound, channel=E)
        from ..core.linalg import norm2

        with np.errstate(all="ignore"):
            nr = norm2(r.x, axis=1)
        norms[: len(nr), i] = np.where(np.isnan(nr), np.inf, nr)
        diverged[i] = r.diverged
        if r.diverged:
            div_at[i] = r.metrics["diverged_at"]
        mu_i = r.metrics.get("max_input")
        max_u[i] = np.nan if mu_i is None else mu_i
        if P is not None:
            with np.errstate(all="ignore"):
                q = np.einsum("ij,jk,ik->i", r.x, np.asarray(P, dtype=float), r.x)
            idx = np.flatnonzero(q <= 1.0)
            if idx.size:
                tub[i] = r.t[idx[0]]
    m = norm_metrics(t, norms, t_final, tol, diverged)
    m.pop("last")
    m.update(diverged=diverged, diverged_at=div_at, time_to_unit_ball=tub, max_input=max_u)
    return RunsResult(name=scheme.name, h=h, t=t, x0=X0.copy(), norms=norms, metrics=m)
