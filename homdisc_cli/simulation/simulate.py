"""Sampled-data simulator and metrics. Numeric only: no I/O.

Plant x' = A x + B u + q_p(t) with u = u_k held on [t_k, t_{k+1}), t_k = k h, and
u_k = scheme.control(x_k + q_m(t_k)). Between samples the plant is propagated exactly
(zero-order hold): x_{k+1} = A_h x_k + B_h u_k + w_k, with w_k the exact one-sample
effect of q_p (:class:`~homdisc_cli.simulation.noise.PerturbationEffect`).

The simulator is plant-level: ``scheme`` is any :class:`homdisc_cli.schemes.protocol.Scheme`
(``name``, ``reset()``, ``control(x) -> (m,)``, ``exact_flow``) and, for ``exact_flow``
schemes (the sampling-free reference), an :class:`~homdisc_cli.schemes.protocol.ExactFlowScheme`
(``advance(tau, x)``: exact closed-loop flow x(t+τ); ``continuous(x)``: u(x)).

Exact-flow schemes: without noise, x_{k+1} = advance(h, x_k) (and the dense points
advance(τ, x_k)). With a perturbation or measurement noise there is no closed form;
the loop x' = A x + B u(x + q_m(t)) + q_p(t) is integrated by fixed-step classical RK4
(``IVP_SUBSTEPS`` steps per sample), sample interval by sample interval, so held
(piecewise-constant) signals are smooth on every integration interval. There
q_m(t) is the held value of the current sample for random kinds, and the sinusoid at t.
The recorded u_k of an exact-flow scheme is u(x_k + q_m(t_k)) (the instantaneous
input at the sample, not a held value).

Divergence: the run stops at the first sample where ‖x‖₂ exceeds
``divergence_bound`` or a state or input is not finite; this is a result
(``metrics["diverged"]``), never an exception, and nothing warns (np.errstate).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass, field
from decimal import Decimal

import numpy as np

from ..core import constants as _C
from ..core.blockform import block_slices
from ..core.linalg import norm2
from ..core.sampled import zoh
from ..schemes.protocol import Scheme
from .noise import PerturbationEffect, Signal

__all__ = ["SimResult", "simulate", "compute_metrics", "norm_metrics", "n_samples", "sample_times",
           "rk4_interval", "plant_setup", "block_metrics"]

RESIDUAL_FRACTION = 0.2  # residual amplitude: max ‖x_k‖₂ over the last 20% of the horizon
IVP_SUBSTEPS = 20  # RK4 steps per sample for the sampling-free reference with noise
#: single-input plants up to this order are stepped in plain floats (schemes with control1)
FLOAT_LOOP_NMAX = 8


@dataclass
class SimResult:
    """One simulated trajectory.

    Parameters
    ----------
    name : str
        The scheme's name.
    h : float
        Sampling period.
    t : ndarray
        (K+1,) sample times t_k (K smaller than planned when the run diverged).
    x : ndarray
        (K+1, n) samples x_k.
    u : ndarray
        (K_u, m), K_u = K or K+1: u[k] is the input held on [t_k, t_{k+1}); K_u = K+1
        only when the run stopped because u_K itself was not finite.
    metrics : dict
        See :func:`compute_metrics`.
    t_dense : ndarray, optional
        Sample times plus ``intersample`` exact points inside each interval (None when
        intersample = 0).
    x_dense : ndarray, optional
        The states at ``t_dense``.
    xm : ndarray, optional
        (K_u, n) the measured states fed to the controller.
    """

    name: str
    h: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    metrics: dict
    t_dense: np.ndarray | None = None
    x_dense: np.ndarray | None = None
    xm: np.ndarray | None = field(default=None, repr=False)

    @property
    def diverged(self) -> bool:
        return bool(self.metrics["diverged"])

    def u_rows(self) -> np.ndarray:
        """u aligned with ``t`` (one row per sample): the last input is repeated on the
        final row when no input follows the last sample."""
        u = self.u
        if len(u) == len(self.t):
            return u
        if len(u) == 0:
            return np.full((len(self.t), u.shape[1]), np.nan)
        return np.vstack([u, u[-1:]])


def n_samples(t_final: float, h: float) -> int:
    """Number of sampling intervals K in [0, t_final].

    t_final is rounded down to a multiple of h, with a 1e-9 relative slack (so
    8.0 / 0.05 gives 160).

    Parameters
    ----------
    t_final : float
        Horizon.
    h : float
        Sampling period.

    Returns
    -------
    int
        K ≥ 1.

    Examples
    --------
    >>> n_samples(8.0, 0.05)
    160
    """
    return max(1, int(math.floor(t_final / h * (1.0 + _C.REL_SLACK) + _C.REL_SLACK)))


def sample_times(K: int, h: float) -> np.ndarray:
    """t_k = k h for k = 0..K, rounded to 12 significant digits (4.65, not 4.6500000001).

    Parameters
    ----------
    K : int
        Number of intervals.
    h : float
        Sampling period.

    Returns
    -------
    ndarray
        (K+1,).
    """
    h = float(h)
    # h = M/10^e with few digits and every k·M below 10^12: k·M/10^e (exact integers, one
    # correctly rounded division) is the 12-digit rounding of k·h (which is within 2.3e-16
    # of the 12-digit decimal k·M/10^e), without formatting each time
    sign, digits, exp = Decimal(repr(h)).as_tuple()
    if not sign and isinstance(exp, int) and -22 <= exp <= 0 and len(digits) <= 12:
        M = int("".join(map(str, digits)))
        if K * M < 10**12:
            return (np.arange(K + 1, dtype=np.int64) * M) / 10.0 ** (-exp)
    t = np.arange(K + 1) * h
    return np.array([float(f"{v:.12g}") for v in t])


def norm_metrics(t: np.ndarray, nr: np.ndarray, t_final: float, settle_tol: float,
                 diverged: np.ndarray) -> dict[str, np.ndarray]:
    """The norm-based run metrics of N runs at once (the one implementation behind
    :func:`compute_metrics` and the Monte Carlo runs of :mod:`homdisc_cli.simulation.montecarlo`).

    Parameters
    ----------
    t : ndarray
        (K+1,) sample times.
    nr : ndarray
        (K+1, N) ‖x_k‖₂ of each run; NaN after the last recorded sample of a run.
    t_final : float
        The planned horizon (for the residual window).
    settle_tol : float
        ‖x‖₂ threshold of the settling time.
    diverged : ndarray
        (N,) bool: the run stopped early (no settling time, no residual).

    Returns
    -------
    dict
        (N,) arrays: ``settling_time`` (NaN = none), ``final_norm``, ``max_norm`` (NaN when
        no sample is finite), ``residual_amplitude`` (NaN when diverged); see
        :func:`compute_metrics` for the definitions.
    """
    t = np.asarray(t, dtype=float)
    nr = np.asarray(nr, dtype=float).reshape(len(t), -1)
    diverged = np.asarray(diverged, dtype=bool).reshape(-1)
    K1, N = nr.shape
    recorded = ~np.isnan(nr)
    last = K1 - 1 - np.argmax(recorded[::-1], axis=0)  # last recorded sample of each run
    cols = np.arange(N)
    above = ~(nr <= settle_tol) & recorded
    any_above = above.any(axis=0)
    last_above = K1 - 1 - np.argmax(above[::-1], axis=0)
    settled = ~diverged & (~any_above | (last_above < last))
    idx = np.where(any_above, last_above + 1, 0).clip(max=K1 - 1)
    settling = np.where(settled, t[idx], np.nan)
    finite = np.isfinite(nr)
    with np.errstate(invalid="ignore"):
        mx = np.where(finite, nr, -np.inf).max(axis=0)
    max_norm = np.where(finite.any(axis=0), mx, np.nan)
    tail = t >= (1.0 - RESIDUAL_FRACTION) * t_final - _C.ROUNDOFF_RTOL * max(1.0, abs(t_final))
    res_rows = np.where(tail[:, None] & recorded, nr, -np.inf)
    residual = res_rows.max(axis=0) if np.any(tail) else np.full(N, -np.inf)
    final = nr[last, cols]
    residual = np.where(np.isfinite(residual) | (residual > 0), residual, final)
    residual = np.where(diverged, np.nan, residual)
    return {"settling_time": settling, "final_norm": final, "max_norm": max_norm,
            "residual_amplitude": residual, "last": last}


def compute_metrics(
    t: np.ndarray,
    x: np.ndarray,
    t_final: float,
    settle_tol: float = _C.SETTLE_TOL,
    diverged: bool = False,
    diverged_at: float | None = None,
    reason: str | None = None,
    u: np.ndarray | None = None,
) -> dict:
    """The run metrics from the samples (t_k, x_k).

    Parameters
    ----------
    t : ndarray
        (K+1,) sample times.
    x : ndarray
        (K+1, n) samples.
    t_final : float
        The planned horizon (for the residual window).
    settle_tol : float
        ‖x‖₂ threshold of the settling time.
    diverged : bool
        The run stopped early (no settling time, no residual).
    diverged_at : float, optional
        When it stopped.
    reason : str, optional
        Why it stopped.
    u : ndarray, optional
        (K_u, m) the inputs applied, for ``max_input``.

    Returns
    -------
    dict
        The keys below.

    - ``settling_time``: the first sample time t_j with ‖x_k‖₂ ≤ tol for every k ≥ j
      (None if the last sample is above tol, or the run diverged);
    - ``final_norm``: ‖x‖₂ at the last recorded sample;
    - ``max_norm``: max_k ‖x_k‖₂;
    - ``residual_amplitude``: max ‖x_k‖₂ over samples with t_k ≥ 0.8 t_final
      (None if the run diverged);
    - ``max_input``: max_k max_j |u_k,j| over the finite inputs (the actuator's peak; None
      without ``u`` or without a finite input);
    - ``diverged``, ``diverged_at`` (time or None), ``diverged_reason`` (text or None).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    with np.errstate(over="ignore", invalid="ignore"):
        nr = norm2(x, axis=1)
    max_input = None
    if u is not None:
        ua = np.abs(np.asarray(u, dtype=float))
        ua = ua[np.isfinite(ua)]
        max_input = float(ua.max()) if ua.size else None
    # a non-finite norm is a recorded value (NaN marks "not recorded" in norm_metrics)
    nr = np.where(np.isnan(nr), np.inf, nr)
    m = norm_metrics(t, nr[:, None], t_final, settle_tol, np.array([bool(diverged)]))

    def _f(v):
        v = float(v[0])
        return None if math.isnan(v) else v

    return {
        "settling_time": _f(m["settling_time"]),
        "final_norm": float(nr[-1]),
        "max_norm": _f(m["max_norm"]),
        "residual_amplitude": _f(m["residual_amplitude"]),
        "max_input": max_input,
        "diverged": bool(diverged),
        "diverged_at": None if diverged_at is None else float(diverged_at),
        "diverged_reason": reason,
        "steps": int(len(t) - 1),
    }


def plant_setup(A, B, h, t_final, perturbation=None, measurement=None, channel=None):
    """The common preamble of the simulators (one trajectory, or N in
    :mod:`homdisc_cli.simulation.montecarlo`): float (A, B), h, the K samples and their times, the
    signals with identically zero ones dropped, the perturbation channel E.

    Parameters
    ----------
    A, B : array_like
        (n, n) and (n, m) (a flat B is one column).
    h, t_final : float
        Sampling period and horizon.
    perturbation, measurement : Signal, optional
        The signals.
    channel : array_like, optional
        E (n×p).

    Returns
    -------
    tuple
        ``(A, B, h, K, t, perturbation, measurement, E)``.
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    h = float(h)
    K = n_samples(t_final, h)
    t = sample_times(K, h)
    if perturbation is not None and perturbation.is_zero:
        perturbation = None
    if measurement is not None and measurement.is_zero:
        measurement = None
    E = None if channel is None else np.asarray(channel, dtype=float).reshape(n, -1)
    return A, B, h, K, t, perturbation, measurement, E


def simulate(
    A,
    B,
    h: float,
    scheme: Scheme,
    x0,
    t_final: float,
    perturbation: Signal | None = None,
    measurement: Signal | None = None,
    settle_tol: float = _C.SETTLE_TOL,
    divergence_bound: float = _C.DIVERGENCE_BOUND,
    intersample: int = 0,
    channel=None,
    progress=None,
) -> SimResult:
    """Simulate ``scheme`` on x' = Ax + Bu + E q_p from ``x0`` over [0, t_final].

    See the module docstring for the propagation; a divergence is a result
    (``metrics["diverged"]``), never an exception.

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    B : array_like
        (n, m) input matrix.
    h : float
        Sampling period.
    scheme : Scheme
        The controller (``control(x)``; exact-flow schemes also ``advance`` and
        ``continuous``).
    x0 : array_like
        (n,) initial state.
    t_final : float
        Horizon.
    perturbation : Signal, optional
        Additive perturbation q_p.
    measurement : Signal, optional
        Measurement noise q_m.
    settle_tol : float
        Threshold of the settling time.
    divergence_bound : float
        The run stops when ‖x‖₂ exceeds it.
    intersample : int
        J exact extra points at t_k + j h/(J+1), j = 1..J, inside each interval (for
        smooth plots; the metrics use the samples only).
    channel : array_like, optional
        E (n×p), where the perturbation enters; None = every state (E = I). The
        perturbation signal then has p components (a matched perturbation: E = B).
    progress : callable, optional
        ``progress(k, K)``, called about a hundred times during the run.

    Returns
    -------
    SimResult
    """
    A, B, h, K, t, perturbation, measurement, E = plant_setup(
        A, B, h, t_final, perturbation, measurement, channel)
    n, m = B.shape
    x0 = np.asarray(x0, dtype=float).reshape(n)
    J = int(intersample)
    qm = measurement.sequence(K + 1, n, h) if measurement is not None else None
    qp = None
    if perturbation is not None:
        if E is None:
            qp = perturbation.sequence(K, n, h)
        else:  # the signal lives in R^p, the state sees E q
            qp = perturbation.sequence(K, E.shape[1], h) @ E.T
    taus = h * np.arange(1, J + 1) / (J + 1)

    scheme.reset()
    exact = bool(scheme.exact_flow)
    tick = _ticker(progress, K)
    if exact and perturbation is None and measurement is None:
        run = _run_flow(scheme, x0, t, h, divergence_bound, taus, tick)
    elif exact:
        run = _run_ivp(A, B, scheme, x0, t, perturbation, qp, measurement, qm, divergence_bound,
                       taus, E, tick)
    else:
        zoh_loop = (_run_zoh1 if m == 1 and n <= FLOAT_LOOP_NMAX
                    and callable(getattr(scheme, "control1", None)) else _run_zoh)
        run = zoh_loop(A, B, h, scheme, x0, t, perturbation, qp, qm, divergence_bound, taus, E,
                       tick)
    if progress is not None:
        progress(K, K)
    xs, us, xms, dense, diverged_at, reason = run
    k_end = len(xs) - 1
    metrics = compute_metrics(t[: k_end + 1], xs, t_final, settle_tol, reason is not None,
                              diverged_at, reason, u=np.asarray(us, dtype=float).reshape(-1, m))
    t_dense = x_dense = None
    if J > 0:
        # samples interleaved with the J points inside each completed interval
        k_int = len(dense)
        tb = np.column_stack([t[:k_int], t[:k_int, None] + taus[None, :]]).reshape(-1)
        xb = np.concatenate([xs[:k_int, None, :], np.asarray(dense).reshape(k_int, J, n)],
                            axis=1).reshape(-1, n)
        t_dense = np.concatenate([tb, t[k_int: k_end + 1]])
        x_dense = np.concatenate([xb, xs[k_int: k_end + 1]])
    return SimResult(
        name=scheme.name, h=h, t=t[: k_end + 1], x=xs,
        u=np.asarray(us, dtype=float).reshape(-1, m), metrics=metrics,
        t_dense=t_dense, x_dense=x_dense, xm=np.asarray(xms, dtype=float).reshape(-1, n),
    )


def _ticker(progress, K: int):
    """A per-sample hook ``tick(k)`` calling ``progress(k, K)`` every ~1% (None if no
    callback: the loops then test one None per sample)."""
    if progress is None:
        return None
    stride = max(1, K // 100)

    def tick(k: int) -> None:
        if k % stride == 0:
            progress(k, K)

    return tick


def _check_state(v: np.ndarray, bound: float) -> str | None:
    """None while v is finite with ‖v‖₂ ≤ bound, else the reason the run stops.

    One dot product per step: the squares can only underflow for states far below the
    bound, and overflow or NaN fall through to the exact, overflow-safe check."""
    vv = float(v @ v)
    if vv <= bound * bound and vv < math.inf:
        return None
    if not np.all(np.isfinite(v)):
        return "state not finite"
    if float(norm2(v)) > bound:
        return f"‖x‖₂ exceeded the divergence bound {bound:.3g}"
    return None


def _run_zoh(A, B, h, scheme, x0, t, pert, qp, qm, bound, taus, E=None, tick=None):
    """Sampled schemes: exact ZOH propagation between samples."""
    n, m = B.shape
    Ah, Bh = zoh(A, B, h)
    K = len(t) - 1
    w = None
    pe = None
    if pert is not None:
        pe = PerturbationEffect(A, pert, h, taus, direction=_direction(E, n))
        w = pe.effects(qp, t[:K])  # (K, J+1, n)
    xs = np.empty((K + 1, n))
    us = np.empty((K + 1, m))
    xms = np.empty((K + 1, n))
    xs[0] = x0
    x = x0
    k_end, ku_end = K, K  # last recorded state index, number of recorded inputs
    diverged_at, reason = None, None
    with np.errstate(all="ignore"):
        for k in range(K):
            if tick is not None:
                tick(k)
            xm = x + qm[k] if qm is not None else x
            xms[k] = xm
            try:
                u = np.asarray(scheme.control(xm), dtype=float).reshape(m)
            except (np.linalg.LinAlgError, OverflowError, FloatingPointError):
                u = np.full(m, np.nan)
            us[k] = u
            if not (math.isfinite(u[0]) if m == 1 else np.all(np.isfinite(u))):
                k_end, ku_end = k, k + 1
                diverged_at, reason = float(t[k]), "control not finite"
                break
            xn = Ah @ x
            xn += (Bh[:, 0] * u[0]) if m == 1 else Bh @ u
            if w is not None:
                xn = xn + w[k, 0]
            r = _check_state(xn, bound)
            if r is not None:
                diverged_at, reason = float(t[k + 1]), r
                if r == "state not finite":
                    k_end, ku_end = k, k + 1
                else:
                    xs[k + 1] = xn
                    k_end, ku_end = k + 1, k + 1
                break
            xs[k + 1] = xn
            x = xn
        dense = _dense_zoh(A, B, taus, xs, us, w, min(k_end, ku_end))
    return xs[: k_end + 1], us[:ku_end], xms[:ku_end], dense, diverged_at, reason


def _dense_zoh(A, B, taus, xs, us, w, k_int):
    """The exact inter-sample points of the first ``k_int`` completed intervals of a ZOH
    run: (k_int, J, n)."""
    n = A.shape[0]
    if not (len(taus) and k_int > 0):
        return np.zeros((0, len(taus), n))
    ABj = [zoh(A, B, tau) for tau in taus]
    Aj = np.stack([a for a, _ in ABj])
    Bj = np.stack([b for _, b in ABj])
    X, U = xs[:k_int], us[:k_int]
    D = np.einsum("jab,kb->kja", Aj, X) + np.einsum("jab,kb->kja", Bj, U)
    if w is not None:
        D = D + w[:k_int, 1:]
    return D


def _run_zoh1(A, B, h, scheme, x0, t, pert, qp, qm, bound, taus, E=None, tick=None):
    """:func:`_run_zoh` for a single-input plant of order n ≤ :data:`FLOAT_LOOP_NMAX` and a
    scheme with ``control1``: the same steps in plain floats (no numpy call per sample;
    the ZOH product A_h x summed in the order of the rows)."""
    n = B.shape[0]
    Ah, Bh = zoh(A, B, h)
    K = len(t) - 1
    w = None
    if pert is not None:
        pe = PerturbationEffect(A, pert, h, taus, direction=_direction(E, n))
        w = pe.effects(qp, t[:K])  # (K, J+1, n)
    Ahl, bl = Ah.tolist(), Bh[:, 0].tolist()
    wl = None if w is None else w[:, 0].tolist()
    qml = None if qm is None else qm.tolist()
    control1 = scheme.control1
    mul, bb, isfinite, inf = operator.mul, bound * bound, math.isfinite, math.inf
    rows = list(zip(Ahl, bl, strict=True))
    x = x0.tolist()
    xs, us, xms = [x], [], []
    xs_append, us_append, xms_append = xs.append, us.append, xms.append
    diverged_at, reason = None, None
    with np.errstate(all="ignore"):
        for k in range(K):
            if tick is not None:
                tick(k)
            xm = x if qml is None else [a + b for a, b in zip(x, qml[k], strict=True)]
            xms_append(xm)
            try:
                u = control1(xm)
            except (np.linalg.LinAlgError, OverflowError, FloatingPointError):
                u = math.nan
            us_append(u)
            if not isfinite(u):
                diverged_at, reason = float(t[k]), "control not finite"
                break
            xn = [sum(map(mul, Ai, x)) + bi * u for Ai, bi in rows]
            if wl is not None:
                xn = [a + b for a, b in zip(xn, wl[k], strict=True)]
            vv = sum(map(mul, xn, xn))
            if not (vv <= bb and vv < inf):
                r = _check_state(np.array(xn), bound)
                if r is not None:
                    diverged_at, reason = float(t[k + 1]), r
                    if r != "state not finite":
                        xs.append(xn)
                    break
            xs_append(xn)
            x = xn
        xs_a = np.array(xs, dtype=float).reshape(-1, n)
        us_a = np.array(us, dtype=float).reshape(-1, 1)
        dense = _dense_zoh(A, B, taus, xs_a, us_a, w, min(len(xs) - 1, len(us)))
    return xs_a, us_a, np.array(xms, dtype=float).reshape(-1, n), dense, diverged_at, reason


def _run_flow(scheme, x0, t, h, bound, taus, tick=None):
    """Exact-flow scheme without noise: x_{k+1} = advance(h, x_k)."""
    n = x0.shape[0]
    K = len(t) - 1
    xs = [x0]
    us = []
    dense = []
    x = x0
    diverged_at, reason = None, None
    with np.errstate(all="ignore"):
        for k in range(K):
            if tick is not None:
                tick(k)
            us.append(np.asarray(scheme.continuous(x), dtype=float).reshape(-1))
            if len(taus):
                dense.append(np.stack([scheme.advance(tau, x) for tau in taus]))
            xn = np.asarray(scheme.advance(h, x), dtype=float).reshape(n)
            r = _check_state(xn, bound)
            if r is not None:
                diverged_at, reason = float(t[k + 1]), r
                if r != "state not finite":
                    xs.append(xn)
                elif dense:
                    dense.pop()
                break
            xs.append(xn)
            x = xn
    return np.array(xs), us, xs[: len(us)], dense, diverged_at, reason


def _direction(E, n: int) -> np.ndarray:
    """E·1: the state direction of a sinusoid that is the same on every channel."""
    return np.ones(n) if E is None else E @ np.ones(E.shape[1])


def rk4_interval(rhs, y, t0: float, dt: float, steps: int, record_every: int = 0):
    """``steps`` classical RK4 steps of y' = rhs(t, y) from (t0, y), for one state (n,) or a
    batch (N, n) (the one integrator of the sampling-free loop with noise).

    Parameters
    ----------
    rhs : callable
        ``rhs(t, y)`` of the shape of ``y``.
    y : ndarray
        Start state(s).
    t0 : float
        Start time.
    dt : float
        Step.
    steps : int
        Number of steps.
    record_every : int, optional
        Also return the states after every ``record_every`` steps (before the last).

    Returns
    -------
    (ndarray, list of ndarray)
        The state after the steps, and the recorded intermediate states. A single state
        stops early when it is no longer finite.
    """
    pts = []
    single = np.ndim(y) == 1
    for j in range(steps):
        tt = t0 + j * dt
        k1 = rhs(tt, y)
        k2 = rhs(tt + 0.5 * dt, y + 0.5 * dt * k1)
        k3 = rhs(tt + 0.5 * dt, y + 0.5 * dt * k2)
        k4 = rhs(tt + dt, y + dt * k3)
        y = y + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if single and not np.all(np.isfinite(y)):
            break
        if record_every and (j + 1) % record_every == 0 and j + 1 < steps:
            pts.append(y)
    return y, pts


def _run_ivp(A, B, scheme, x0, t, pert, qp, meas, qm, bound, taus, E=None, tick=None):
    """Exact-flow scheme with noise: fixed-step classical RK4 (see module doc).

    An adaptive solver is the wrong tool here: with noise the sampling-free loop chatters
    on a tiny scale around the origin, where the field is only Hölder (μ < 0), and an
    adaptive DOP853 step control then takes minutes per trajectory. RK4 with
    ``IVP_SUBSTEPS`` (rounded up to a multiple of the dense-output points) steps per
    sample costs a fixed 4·IVP_SUBSTEPS control evaluations per sample; held signals are
    constant on each sample interval, the sinusoid is evaluated at the RK4 stages.
    """
    n = x0.shape[0]
    K = len(t) - 1
    J = len(taus)
    per = -(-IVP_SUBSTEPS // (J + 1))  # substeps between dense points
    M = per * (J + 1)
    xs = [x0]
    us, xms, dense = [], [], []
    x = x0
    diverged_at, reason = None, None
    zeros = np.zeros(n)
    pdir = _direction(E, n)

    def q_at(sig, seq, k, tt, direction=None):
        if sig is None:
            return zeros
        if sig.held:
            return seq[k]
        if direction is not None:
            return sig.sinusoid_at(tt, 1)[..., 0] * direction
        return sig.sinusoid_at(tt, n)

    with np.errstate(all="ignore"):
        for k in range(K):
            if tick is not None:
                tick(k)
            xm = x + q_at(meas, qm, k, t[k])
            xms.append(xm)
            us.append(np.asarray(scheme.continuous(xm), dtype=float).reshape(-1))

            def rhs(tt, y, k=k):
                u = np.asarray(scheme.continuous(y + q_at(meas, qm, k, tt)), dtype=float)
                return A @ y + B @ u.reshape(-1) + q_at(pert, qp, k, tt, pdir)

            xn, pts = rk4_interval(rhs, x, t[k], (t[k + 1] - t[k]) / M, M, per)
            r = _check_state(xn, bound)
            if r is not None:
                diverged_at, reason = float(t[k + 1]), r
                if r != "state not finite":
                    xs.append(xn)
                break
            if J:
                dense.append(np.array(pts))
            xs.append(xn)
            x = xn
    return np.array(xs), us, xms, dense, diverged_at, reason


def block_metrics(t, X, blocks, tol: float = _C.SETTLE_TOL) -> list[dict]:
    """Per-block settling time (on ‖x_i‖₂), final and max norm of a trajectory.

    Parameters
    ----------
    t : ndarray, shape (N,)
        Sample times.
    X : ndarray, shape (N, n)
        Sampled states, in the block coordinates.
    blocks : sequence of int
        Block sizes.
    tol : float, optional
        Settling threshold: ``settling_time`` is the first sample time after which
        ‖x_{i,k}‖₂ ≤ tol for every later sample, else None.

    Returns
    -------
    list of dict
        One per block.
    """
    t = np.asarray(t, dtype=float)
    X = np.asarray(X, dtype=float)
    out = []
    for i, s in enumerate(block_slices(blocks)):
        with np.errstate(over="ignore", invalid="ignore"):
            r = norm2(X[:, s], axis=1)
        bad = ~(r <= tol)  # NaN counts as not settled
        if not np.any(bad):
            ts = float(t[0])
        else:
            last = int(np.flatnonzero(bad)[-1])
            ts = float(t[last + 1]) if last + 1 < len(t) else None
        fin = np.isfinite(r)
        out.append({
            "index": i + 1,
            "size": s.stop - s.start,
            "settling_time": ts,
            "final_norm": float(r[-1]) if np.isfinite(r[-1]) else None,
            "max_norm": float(r[fin].max()) if np.any(fin) else None,
        })
    return out
