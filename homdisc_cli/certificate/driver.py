"""certify_design: the certificate of Theorem 5 for one Assumption-1 design. No I/O."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..core import constants as _C
from ..core.flow import Flow
from ..errors import AssumptionError, HomdiscError
from ..schemes.sampling import Sampler
from .kernel import CHUNK_STATES, _Kernel, _trajectories
from .radii import lower_minus_radius, upper_plus_radius
from .result import Certificate, Radius

__all__ = ["certify_design", "check_assumptions", "sphere_samples", "delta_grid",
           "theta_norms", "AssumptionError", "DEFAULTS"]

#: grid sizes and k_max of the ``certify:`` section of the spec
DEFAULTS = dict(delta_points=200, sphere_points=2000, k_max=10, seed=0, delta_min_fraction=1e-3)


def check_assumptions(design) -> None:
    """Raise :class:`AssumptionError` (naming the failing assumption) unless the design is
    under Assumption 1 with μ ≠ 0, the setting of Theorem 5.

    Parameters
    ----------
    design : Design
        The design to check.

    Raises
    ------
    AssumptionError
        Naming the failing assumption.
    """
    if design.m != 1:
        raise AssumptionError(
            f"certify: Assumption 1 requires a single input (m = 1), got m = {design.m}; "
            "multi-input plants (Assumption 2) are certified block by block"
        )
    if not design.nilpotent:
        raise AssumptionError(
            "certify: Assumption 1 fails: A is not nilpotent "
            f"(relative residual ‖A^n‖ = {design.nilpotency_residual:.3g})"
        )
    if design.n_tilde != design.n:
        raise AssumptionError("certify: Assumption 1 fails: (A, B) is not controllable")
    if design.mu == 0:
        raise AssumptionError("certify: mu must be nonzero (mu = 0 is linear feedback)")
    dil = design.dil
    if not (dil.eigen_ok and dil.real):
        raise AssumptionError(
            "certify: G_d has no real, well-conditioned eigendecomposition "
            "(impossible under Assumption 1; check A, B)"
        )



def sphere_samples(P: np.ndarray, count: int, seed: int = 0) -> np.ndarray:
    """``count`` points of the unit P-sphere {‖v‖ = 1}: v = P^{−1/2} g/|g|, g ~ N(0, I)
    from ``numpy.random.default_rng(seed)`` (deterministic).

    Parameters
    ----------
    P : array_like
        (n, n) weight.
    count : int
        Number of points.
    seed : int
        Seed of the generator.

    Returns
    -------
    ndarray
        (count, n), unit P-norm rows.
    """
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    w, U = np.linalg.eigh(0.5 * (P + P.T))
    Pmh = (U / np.sqrt(w)) @ U.T
    g = np.random.default_rng(seed).standard_normal((count, n))
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    v = g @ Pmh.T
    # renormalize in the P-norm (removes the rounding of P^{-1/2})
    v /= np.sqrt(np.einsum("ki,ij,kj->k", v, P, v))[:, None]
    return v


#: largest |exponent| of the dilations d(s_δ) = e^{G_d s_δ} the δ grid may need
MAX_DILATION_EXPONENT = _C.DILATION_EXP_MAX


def _check_dilation_range(dil, mu: float, ratios: np.ndarray, r_star: float,
                          min_fraction: float) -> None:
    """The trajectories of every δ are computed in dilated coordinates, s_δ = −ln(δĥ/h₀)/μ
    (Lemma 1): e^{λ s_δ} must be a floating-point number. For a small |μ| or a tiny
    ``delta_min_fraction`` it is not; refuse with what would work instead of
    producing NaN."""
    lam = float(np.max(np.abs(dil.lam.real))) if np.size(dil.lam) else 1.0
    if not (np.all(np.isfinite(ratios)) and np.all(ratios > 0)):
        worst = math.inf
    else:
        worst = lam * float(np.max(np.abs(np.log(ratios)))) / abs(mu)
    if worst <= MAX_DILATION_EXPONENT:
        return
    span = MAX_DILATION_EXPONENT * abs(mu) / lam  # |ln(δĥ/h₀)| allowed
    smallest = math.exp(-span) / r_star if math.isfinite(r_star) and r_star > 0 else math.inf
    if 0 < smallest < 1 and abs(math.log(r_star)) < span:
        hint = (f"set certify.delta_min_fraction >= {smallest * 1.01:.3g} (now "
                f"{min_fraction:.3g})")
    else:
        hint = "no δ grid is representable: use a larger |μ|"
    raise HomdiscError(
        f"certify: with mu = {mu:.6g} the δ grid needs dilations e^(±{worst:.3g}) "
        "(beyond the floating-point range: the dilation exponent is ln δ / |μ|); " + hint
    )


def delta_grid(r_star: float, points: int, min_fraction: float) -> np.ndarray:
    """Geometric grid of [min_fraction·r*, r*] with ``points`` points, ending at r*.

    Parameters
    ----------
    r_star : float
        Upper end r*.
    points : int
        Number of points (≥ 2).
    min_fraction : float
        Lower end as a fraction of r*, in (0, 1).

    Returns
    -------
    ndarray

    Raises
    ------
    HomdiscError
        For fewer than 2 points or a fraction outside (0, 1).
    """
    if points < 2:
        raise HomdiscError("certify: delta_points must be >= 2")
    if not 0 < min_fraction < 1:
        raise HomdiscError("certify: delta_min_fraction must lie in (0, 1)")
    g = np.geomspace(min_fraction * r_star, r_star, points)
    g[-1] = r_star
    return g


def theta_norms(design, deltas, samples, k_max: int, h: float | None = None) -> np.ndarray:
    """‖Θ_k(δ, v)v‖_d for k = 1..k_max, every δ in ``deltas`` (units of ĥ) and every
    sample v (rows of ``samples``, unit P-norm): array (k_max, len(deltas), len(samples)).
    0 where the trajectory reached the origin, +inf where it diverged. Same kernel as
    :func:`certify_design` (base step ``h``, default ĥ).

    Parameters
    ----------
    design : Design
        An Assumption-1 design.
    deltas : array_like
        δ values (units of ĥ).
    samples : array_like
        (N, n) unit P-norm starting points.
    k_max : int
        Number of steps.
    h : float, optional
        Base step (default ĥ).

    Returns
    -------
    ndarray
        (k_max, len(deltas), N).

    Raises
    ------
    AssumptionError
        Outside Assumption 1.
    """
    check_assumptions(design)
    deltas = np.atleast_1d(np.asarray(deltas, dtype=float))
    hhat = design.hhat
    flow = Flow(design)
    base = Sampler(design, hhat if h is None else float(h), flow=flow)
    ker = _Kernel(design, flow, base, deltas)
    c0 = np.asarray(samples, dtype=float) @ ker.Vinv.T
    return _trajectories(ker, c0, None, int(k_max), keep_all=True)[2]


def certify_design(
    design,
    h: float | None = None,
    delta_points: int = DEFAULTS["delta_points"],
    sphere_points: int = DEFAULTS["sphere_points"],
    k_max: int = DEFAULTS["k_max"],
    seed: int = DEFAULTS["seed"],
    delta_min_fraction: float = DEFAULTS["delta_min_fraction"],
    progress: Callable[[int, int], None] | None = None,
    refine: bool = True,
) -> Certificate:
    """Numerical certificate of Theorem 5 for one Assumption-1 design.

    ``h``: the base step h₀ of the computation (default ĥ). By Lemma 1 the result
    does not depend on it (tests check this); all δ values are reported in units of ĥ.
    ``progress(done, total)`` is called after each chunk of δ rows of the trajectories.
    Raises :class:`AssumptionError` outside Assumption 1, HomdiscError for bad arguments.

    Parameters
    ----------
    design : Design
        An Assumption-1 design (single input, A nilpotent, μ ≠ 0).
    h : float, optional
        Base step h₀ (default ĥ); the result does not depend on it (Lemma 1).
    delta_points : int
        Size of the δ grid.
    sphere_points : int
        Number of sphere samples.
    k_max : int
        Largest k searched.
    seed : int
        Seed of the sphere samples.
    delta_min_fraction : float
        Smallest δ as a fraction of r*.
    progress : callable, optional
        ``progress(done, total)`` after each chunk of δ rows.
    refine : bool
        After the grid, maximize ‖Θ_k(δ, v)v‖_d locally over (δ, v) from the worst grid
        points of the grid's k* (and of the next k while the refined value fails):
        ``Certificate.refined``; the verdict uses the refined values.

    Returns
    -------
    Certificate
    """
    t0 = time.perf_counter()
    check_assumptions(design)
    for name, val, lo in (("delta_points", delta_points, 2), ("sphere_points", sphere_points, 1),
                          ("k_max", k_max, 1)):
        if int(val) != val or val < lo:
            raise HomdiscError(f"certify: {name} must be an integer >= {lo} (got {val})")
    delta_points, sphere_points, k_max = int(delta_points), int(sphere_points), int(k_max)
    n, mu, rho = design.n, float(design.mu), float(design.rho)
    dil = design.dil
    hhat = design.hhat
    h0 = hhat if h is None else float(h)
    if not (h0 > 0 and math.isfinite(h0)):
        raise HomdiscError(f"certify: h must be a positive number (got {h})")
    flow = Flow(design)
    base = Sampler(design, h0, flow=flow)
    F0, L0 = base.Fh, base.Lh
    rho0 = (hhat / h0) ** (1.0 / mu)  # local radius at h₀: (ĥ/h₀)^{1/μ}

    # ---- radius and r*
    if mu < 0:
        r_lm = lower_minus_radius(F0, dil, rho0) / rho0
        radius = Radius(
            "r_lower_minus",
            r_lm,
            False,
            "r̲⁻ of Lemma 2: sup{r ∈ (0,1] : max_{i=1..n} "
            "‖F_ĥ^{i−1} d(ln r)‖ ≤ 1} (P-induced norms), by bisection on ln r; "
            "r* = (r̲⁻)^μ",
        )
        r_star = r_lm**mu
    else:
        r_up = upper_plus_radius(F0, L0, dil, rho0) / rho0
        radius = Radius(
            "r_upper_plus_bound",
            r_up,
            True,
            "a bound, not the exact r̄⁺: (1 + 1e-6) × the smallest r with "
            "Σ_{i=1..n} ‖d(−ln r) F_ĥ^{i−1} L_ĥ‖ ≤ 1 (triangle inequality; exceeds "
            "max_{‖v_i‖≤1} ‖Σ F_ĥ^{i−1} L_ĥ v_i‖_d); r* = (r̄⁺)^μ",
        )
        r_star = r_up**mu
    deltas = delta_grid(r_star, delta_points, delta_min_fraction)
    _check_dilation_range(dil, mu, deltas * hhat / h0, r_star, delta_min_fraction)
    t_radius = time.perf_counter()

    # ---- k* = 1: Δ(δ) = P − M_δ(1)ᵀ P M_δ(1) = −(EᵀP + PE + EᵀPE), E = M_δ(1) − I
    ker = _Kernel(design, flow, base, deltas)
    Vinvm = ker.Vinv
    E1 = ker.M1_minus_I(flow, deltas, hhat)
    P = dil.P
    PE = np.einsum("ij,djk->dik", P, E1)
    Delta = -(PE + np.transpose(PE, (0, 2, 1)) + np.einsum("dji,djk->dik", E1, PE))
    Delta = 0.5 * (Delta + np.transpose(Delta, (0, 2, 1)))
    lam_min = np.linalg.eigvalsh(Delta)[:, 0]
    M1 = E1 + np.eye(n)[None]
    T = np.einsum("ij,djk,kl->dil", dil.Ph, M1, dil.Pmh)
    _U, sig, Wt = np.linalg.svd(T)
    M_norm = sig[:, 0]
    kappa = np.where(ker.quad, 1.0 + dil.opnorm(E1), ker.kappa_direct)
    v_worst = np.einsum("ij,dj->di", dil.Pmh, Wt[:, 0, :])  # unit P-norm, ‖M v‖ = ‖M‖
    t_k1 = time.perf_counter()

    # ---- k ≥ 1: trajectories Θ_k(δ, v)v, the same sphere samples for every δ plus the
    # worst k = 1 direction of each δ; in chunks of δ rows (cache-sized arrays)
    V0 = sphere_samples(P, sphere_points, seed)  # (N, n)
    N = sphere_points + 1
    c0 = V0 @ Vinvm.T  # (N, n) eigen-coordinates
    cw = v_worst @ Vinvm.T  # (D, n)
    worst = np.zeros((k_max, delta_points))
    ndiv = np.zeros((k_max, delta_points), dtype=int)
    arg = np.zeros((k_max, delta_points), dtype=int)
    rows = max(1, CHUNK_STATES // N)
    starts = list(range(0, delta_points, rows))
    for ci, a in enumerate(starts):
        sl = slice(a, min(a + rows, delta_points))
        w, nd, ag = _trajectories(ker.chunk(sl), c0, cw[sl], k_max, with_arg=True)
        worst[:, sl], ndiv[:, sl], arg[:, sl] = w, nd, ag
        if progress is not None:
            progress(ci + 1, len(starts))
    t_traj = time.perf_counter()
    cert = Certificate(
        n=n,
        mu=mu,
        rho=rho,
        hhat=hhat,
        base_step=h0,
        r_star=float(r_star),
        radius=radius,
        F_nilpotency_residual=float(base.F_nilpotency_residual),
        deltas=deltas,
        lambda_min=lam_min,
        M_norm=M_norm,
        kappa=kappa,
        worst=worst,
        diverged=ndiv,
        delta_points=delta_points,
        sphere_points=sphere_points,
        k_max=k_max,
        seed=int(seed),
        delta_min_fraction=float(delta_min_fraction),
        timings={
            "radius_s": t_radius - t0,
            "k1_s": t_k1 - t_radius,
            "trajectories_s": t_traj - t_k1,
        },
    )
    if refine:
        _refine(cert, design, flow, base, deltas, V0, v_worst, arg)
    t_end = time.perf_counter()
    cert.timings["refine_s"] = t_end - t_traj
    cert.timings["total_s"] = t_end - t0
    return cert


def _refine(cert: Certificate, design, flow, base, deltas, V0, v_worst, arg) -> None:
    """Local maximization off the grid (:mod:`.refine`) for the grid's k*, then for each
    next k whose grid values pass while the refined value of the previous one fails."""
    from .refine import Refiner, starting_points

    R = Refiner(design, flow, base, float(deltas[0]), float(deltas[-1]))
    for k in range(1, cert.k_max + 1):
        if not cert.k_ok_grid(k):
            continue
        starts = starting_points(cert.worst[k - 1], arg[k - 1], deltas, V0, v_worst)
        cert.refined[k] = R.maximize(k, starts)
        if cert.k_ok(k):
            break
    cert.refine_evaluations = R.evaluations
