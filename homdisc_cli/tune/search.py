"""Tuning the design from the consistency condition (the paper's closing open problem).

No I/O. For a single-input pair (A, B) under Assumption 1 and fixed (μ, ρ), the
solutions (X, Y) of the equality in (10) with X ≻ 0, G_dX + XG_dᵀ ≻ 0 and X_11 = 1 (in
chain coordinates) are parameterized by γ ∈ (0, ∞)^{n−1} through the block construction
of :mod:`homdisc_cli.synthesis.design_block`: every γ gives a member of the family that satisfies
the equality to rounding, and every member has exactly one γ. The search runs in
θ = ln γ ∈ ℝ^{n−1} (unconstrained), optionally with ln ρ, and over μ in a user range.

Objective: the certificate of Theorem 5 itself, evaluated by
:func:`homdisc_cli.certificate.certify_design` on a coarse grid (plus the hardest sphere
directions found by full-grid checks so far, through
:func:`homdisc_cli.certificate.theta_norms`): the smallest k* ≤ k_max first, then the largest
margin. As one number (smaller is better)

    score = (k* − 1) + max‖Θ_{k*}(δ, v)v‖_d        when some k ≤ k_max passes,
    score = k_max + min_k max‖Θ_k(δ, v)v‖_d        when none does,

so a certified design always scores below k_max and an uncertified one above. It is a
max over samples (non-smooth): Nelder–Mead (scipy) minimizes it, restarted from the
SDP objectives' solutions and the block design. Every candidate that passes on the
coarse grid is re-checked with the full grid; only a full-grid certificate counts.

Search over μ (when a range is allowed): the spec's μ first (half the budget); if no
certified design is found there, the end of the range farthest from it (nearest 0), and
once that certifies, bisection between it and the spec's μ (the nearest μ that
certifies, to the resolution the budget allows).

Two budgets: a number of objective evaluations (``max_evaluations``) and a wall-clock
deadline (``budget``, seconds). With ``max_evaluations`` the μ schedule shares
evaluations, not seconds, so the search is deterministic for a fixed seed on any machine
as long as the evaluation count is what stops it; the deadline stays a safety stop.
``TuneResult.stopped_by`` says which budget acted (None: the search ended by itself).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..certificate.driver import DEFAULTS as CERTIFY_DEFAULTS
from ..core import constants as _C
from ..errors import DesignError, HomdiscError
from ..synthesis.design import OBJECTIVES, Design, design_controller
from ..synthesis.design_block import chain_coordinates, chain_gamma

__all__ = ["TuneResult", "TuneOptions", "tune_design", "score_of", "family_design"]


#: default of the spec's ``tune.budget`` (seconds; a deadline, final checks included)
DEFAULT_BUDGET = 120.0


@dataclass
class TuneOptions:
    """Search settings (the spec's ``tune:`` section and ``certify:`` grid)."""

    mu_range: tuple[float, float] | None = None
    rho_range: tuple[float, float] | None = None
    budget: float = DEFAULT_BUDGET
    seed: int = 0
    max_evaluations: int | None = None  # objective evaluations (None: the deadline only)
    # the final (full-grid) certificate: the spec's certify section
    delta_points: int = CERTIFY_DEFAULTS["delta_points"]
    sphere_points: int = CERTIFY_DEFAULTS["sphere_points"]
    k_max: int = CERTIFY_DEFAULTS["k_max"]
    delta_min_fraction: float = CERTIFY_DEFAULTS["delta_min_fraction"]
    certify_seed: int = CERTIFY_DEFAULTS["seed"]
    # the coarse grid of the search
    coarse_delta_points: int = 24
    coarse_sphere_points: int = 150
    medium_delta_points: int = 64  # the intermediate check before a full one
    medium_sphere_points: int = 500
    hard_samples: int = 8  # hardest directions kept from each failed check
    maxfev: int = 60  # objective evaluations per Nelder–Mead run
    mu_bisect: int = 4  # bisection steps toward the spec's μ


@dataclass
class TuneResult:
    """What :func:`tune_design` found. ``design`` is the best design reached (certified on
    the full grid when ``certified``); ``certificate`` its full-grid certificate."""

    design: Design
    certificate: object  # homdisc_cli.certificate.Certificate
    certified: bool
    mu: float
    rho: float
    gamma: np.ndarray
    start: dict  # kstar, margin, score, objective of the starting (default) design
    nearest_mu: float | None  # the μ that certified nearest to the spec's, if any
    trace: list[dict] = field(default_factory=list)  # one row per objective evaluation
    evaluations: int = 0
    full_checks: int = 0
    wall_s: float = 0.0
    stopped_by: str | None = None  # "evaluations", "time" or None (ended by itself)
    mu_tried: list[dict] = field(default_factory=list)
    max_evaluations: int | None = None

    @property
    def stopped_by_budget(self) -> bool:
        """Whether the wall-clock deadline stopped the search (then the result may depend
        on the machine's speed)."""
        return self.stopped_by == "time"

    @property
    def kstar(self) -> int | None:
        return self.certificate.kstar

    @property
    def worst(self) -> float | None:
        """max ‖Θ_{k*}(δ, v)v‖_d of the final certificate (grid and refinement)."""
        return self.certificate.kstar_worst

    @property
    def margin(self) -> float | None:
        """The final certificate's normalized margin (k* = 1: min λ_min(Δ(δ))/δ; k* > 1:
        min (1 − ‖Θ_{k*} v‖_d)/δ), None without k*."""
        return self.certificate.margin

    def summary(self) -> dict:
        c = self.certificate
        return {
            "certified": self.certified,
            "mu": self.mu,
            "rho": self.rho,
            "gamma": [float(g) for g in self.gamma],
            "kstar": c.kstar,
            "worst": self.worst,
            "margin": self.margin,
            "start": self.start,
            "nearest_mu": self.nearest_mu,
            "evaluations": self.evaluations,
            "full_checks": self.full_checks,
            "wall_s": self.wall_s,
            "max_evaluations": self.max_evaluations,
            "stopped_by": self.stopped_by,
            "stopped_by_budget": self.stopped_by_budget,
            "mu_tried": self.mu_tried,
        }


class _Budget(Exception):
    """The time budget is spent."""


class _EvaluationBudget(_Budget):
    """The evaluation budget is spent."""


class _MuBudget(Exception):
    """The share of the budget for the current μ is spent."""


class _Done(Exception):
    """A design certified on the full grid was found at the μ being searched."""


def score_of(worst_per_k: np.ndarray, ok_per_k: np.ndarray) -> tuple[float, int | None]:
    """(score, k*) of the module docstring from max‖Θ_k v‖_d per k and whether k passes.

    Parameters
    ----------
    worst_per_k : ndarray
        Worst ‖Θ_k v‖_d on the grid for k = 1..k_max (inf: not computed).
    ok_per_k : ndarray of bool
        Whether k passes (every grid value < 1).
    """
    worst_per_k = np.asarray(worst_per_k, dtype=float)
    k_max = worst_per_k.size
    for k in range(1, k_max + 1):
        if ok_per_k[k - 1]:
            return float(k - 1 + worst_per_k[k - 1]), k
    w = np.where(np.isfinite(worst_per_k), worst_per_k, _C.HUGE)
    return float(k_max + min(float(np.min(w)), 1e6)), None


def _full_score(cert) -> tuple[float, int | None]:
    """score_of a full certificate on its refined values (accepted only on those)."""
    k_max = cert.k_max
    return score_of([cert.worst_of(k) for k in range(1, k_max + 1)],
                    [cert.k_ok(k) for k in range(1, k_max + 1)])


def family_design(A, B, mu: float, rho: float, gamma) -> Design:
    """The member γ of the design family (block construction, X_11 = 1).

    Parameters
    ----------
    A : array_like
        (n, n) plant matrix.
    B : array_like
        (n, 1) input matrix.
    mu : float
        Homogeneity degree μ.
    rho : float
        Convergence rate ρ > 0.
    gamma : ndarray
        The member γ ∈ (0, ∞)^{n−1} of the closed-form family.
    """
    return design_controller(A, B, mu, rho, method="block", gamma=gamma, normalization="x11")


def design_gamma(design: Design) -> np.ndarray:
    """γ of a design (any X, Y solving (10)): its coordinates in the family."""
    T = chain_coordinates(design.A0, design.B)
    Ti = np.linalg.inv(T)
    Xc = Ti @ design.X @ Ti.T
    return chain_gamma(Xc, design.mu)


class _Search:
    def __init__(self, A, B, opts: TuneOptions, progress, deadline: float):
        self.A, self.B, self.o = A, B, opts
        self.progress = progress
        self.deadline = deadline
        self.trace: list[dict] = []
        self.hard: list[np.ndarray] = []  # hard directions (original coordinates)
        self.full_checks = 0
        self.best = None  # (score, certified_full, design, cert, gamma)
        self.best_cert = None  # best full-grid certified (design, cert, gamma, mu, rho)
        self.cache: dict = {}
        self.phase = "start"
        self.mu_deadline = deadline
        self.mu_evaluations: int | None = None  # the current μ's share of evaluations ends here
        self.full_s = 0.0  # longest full-grid check so far (the budget keeps room for one)
        self.coarse_s = 0.0  # longest coarse + medium evaluation so far

    # ---------------------------------------------------------------- evaluation
    def _check_time(self, ahead: float = 0.0, global_only: bool = False):
        """Stop when the next piece of work (``ahead`` seconds, measured on the previous
        ones) would end past the deadline: the budget is a deadline, not a start time.
        ``global_only``: only the whole search's deadline counts (a candidate that passed
        the coarse and medium grids gets its full check even when the share of the
        current μ is spent). A new evaluation is also refused once the evaluation budget
        (or the current μ's share of it) is spent."""
        if not global_only and self.o.max_evaluations is not None:
            done = len(self.trace)
            if done >= self.o.max_evaluations:
                raise _EvaluationBudget
            if self.mu_evaluations is not None and done >= self.mu_evaluations:
                raise _MuBudget
        now = time.perf_counter() + ahead
        if now > self.deadline:
            raise _Budget
        if not global_only and now > self.mu_deadline:
            raise _MuBudget

    def coarse(self, design: Design, delta_points=None, sphere_points=None):
        """(score, k*) on a reduced grid (default: the coarse one) plus the hard samples."""
        from ..certificate import certify_design, theta_norms

        o = self.o
        c = certify_design(design, delta_points=delta_points or o.coarse_delta_points,
                           sphere_points=sphere_points or o.coarse_sphere_points,
                           k_max=o.k_max, seed=o.seed, delta_min_fraction=o.delta_min_fraction,
                           refine=False)
        worst = c.per_k_worst.copy()
        ok = np.array([c.k_ok(k) for k in range(1, o.k_max + 1)])
        if self.hard:
            H = np.array(self.hard)
            pn = np.sqrt(np.einsum("ki,ij,kj->k", H, design.P, H))
            V = H / pn[:, None]
            th = theta_norms(design, c.deltas, V, o.k_max)  # (k, D, N)
            hw = th.max(axis=(1, 2))
            worst = np.maximum(worst, hw)
            ok &= hw < 1.0
        return (*score_of(worst, ok), c)

    def evaluate(self, mu: float, rho: float, gamma: np.ndarray, phase: str):
        """Coarse score of the family member; full check when it passes coarsely."""
        key = (round(mu, 14), round(rho, 14), tuple(np.round(np.log(gamma), 12)))
        if key in self.cache:
            return self.cache[key]
        self._check_time(self.coarse_s)
        t_eval = time.perf_counter()
        try:
            d = family_design(self.A, self.B, mu, rho, gamma)
            score, k, _ = self.coarse(d)
        except (HomdiscError, np.linalg.LinAlgError, FloatingPointError, ValueError):
            d, score, k = None, math.inf, None
        row = {"evaluation": len(self.trace) + 1, "phase": phase, "mu": mu, "rho": rho,
               "kstar": k, "score": score, "worst": None, "full_check": False,
               "certified": False, "t": time.perf_counter()}
        if k is not None:
            row["worst"] = score - (k - 1)
        self.trace.append(row)
        if d is not None and k is not None:
            o = self.o
            _sm, km, cm = self.coarse(d, o.medium_delta_points, o.medium_sphere_points)
            row["medium_check"] = True
            if km is None:
                self._harvest(d, o.medium_delta_points, o.medium_sphere_points, cm)
                score = self.o.k_max + 0.25 + 0.25 * math.tanh(score)
                k = None
        self.coarse_s = max(self.coarse_s, time.perf_counter() - t_eval)
        if d is not None and k is not None:
            self._check_time(self.full_s, global_only=True)
            cert = self.full(d)
            row["full_check"] = True
            row["certified"] = cert.holds
            if cert.holds:
                fs, fk = _full_score(cert)
                self._offer_certified(d, cert, gamma, mu, rho, fs)
                score = min(score, fs) if fk is not None else score
                row["score"], row["kstar"] = score, fk
                self.cache[key] = score
                raise _Done
            else:
                score = self.o.k_max + 0.5 + 0.5 * math.tanh(score)  # failed the full grid
        row["score"], row["kstar"] = score, k
        if d is not None:
            self._offer(score, d, gamma, mu, rho)
        self.cache[key] = score
        if self.progress is not None:
            self.progress(self.status())
        return score

    def full(self, design: Design):
        """Full-grid certificate; when it fails, keep the hardest directions."""
        from ..certificate import certify_design

        o = self.o
        self.full_checks += 1
        t = time.perf_counter()
        cert = certify_design(design, delta_points=o.delta_points,
                              sphere_points=o.sphere_points, k_max=o.k_max,
                              seed=o.certify_seed, delta_min_fraction=o.delta_min_fraction)
        self.full_s = max(self.full_s, time.perf_counter() - t)
        if not cert.holds:
            self._harvest(design, o.delta_points, o.sphere_points, cert, o.certify_seed)
        return cert

    def _harvest(self, design, delta_points, sphere_points, cert=None, seed=None):
        """Keep the hardest sphere directions of a failed check (at its worst δ for the
        best k), so that the coarse objective sees them from now on."""
        from ..certificate import certify_design, sphere_samples, theta_norms

        o = self.o
        if o.hard_samples <= 0:
            return
        seed = o.seed if seed is None else seed
        if cert is None:
            cert = certify_design(design, delta_points=delta_points,
                                  sphere_points=sphere_points, k_max=o.k_max, seed=seed,
                                  delta_min_fraction=o.delta_min_fraction, refine=False)
        k = int(np.argmin(cert.per_k_worst)) + 1
        V = sphere_samples(design.P, sphere_points, seed)
        j = int(np.argmax(cert.worst[k - 1]))  # the worst δ at the best k
        th = theta_norms(design, cert.deltas[j : j + 1], V, k)[k - 1, 0]  # (N,)
        for i in np.argsort(-th)[: o.hard_samples]:
            self.hard.append(V[i].copy())

    def _offer(self, score, d, gamma, mu, rho):
        if self.best is None or score < self.best[0]:
            self.best = (score, d, np.array(gamma), mu, rho)

    def _offer_certified(self, d, cert, gamma, mu, rho, score):
        b = self.best_cert
        # nearest μ to the spec's first, then the score
        key = (abs(mu - self.mu0), score)
        if b is None or key < b[0]:
            self.best_cert = (key, d, cert, np.array(gamma), mu, rho)

    def status(self) -> dict:
        b = self.best_cert
        row = self.trace[-1] if self.trace else {}
        return {
            "evaluations": len(self.trace),
            "mu": row.get("mu"),
            "certified": b is not None,
            "kstar": b[2].kstar if b else None,
            "margin": b[2].margin if b else None,
            "best_mu": b[4] if b else None,
            "phase": self.phase,
        }

    # ---------------------------------------------------------------- search at one μ
    def starts(self, mu: float, rho: float) -> list[tuple[str, np.ndarray]]:
        """γ of the SDP objectives' solutions and of the default block design."""
        out = []
        n = self.A.shape[0]
        for obj in OBJECTIVES:
            try:
                d = design_controller(self.A, self.B, mu, rho, objective=obj)
                g = design_gamma(d)
                if np.all(np.isfinite(g)) and np.all(g > 0):
                    out.append((f"sdp:{obj}", g))
            except (HomdiscError, np.linalg.LinAlgError, ValueError):
                continue
        out.append(("block", np.ones(n - 1)))
        return out

    def at_mu(self, mu: float, rho: float, maxfev: int, share: float = 1.0) -> bool:
        """Search the family at this μ (ρ too, if a range is given) for at most ``share``
        of the remaining budget (of evaluations when ``max_evaluations`` is set, else of
        time). True if certified."""
        now = time.perf_counter()
        if self.o.max_evaluations is not None:
            left = max(self.o.max_evaluations - len(self.trace), 0)
            self.mu_evaluations = len(self.trace) + math.ceil(share * left)
        else:
            self.mu_deadline = now + share * max(self.deadline - now, 0.0)
        try:
            self._at_mu(mu, rho, maxfev)
        except (_Done, _MuBudget):
            pass
        finally:
            self.mu_deadline = self.deadline
            self.mu_evaluations = None
        return self._certified_at(mu)

    def _at_mu(self, mu: float, rho: float, maxfev: int) -> None:
        from scipy.optimize import minimize

        o = self.o
        starts = self.starts(mu, rho)
        scored = []
        for name, g in starts:
            self.phase = f"μ={mu:.4g} start {name}"
            s = self.evaluate(mu, rho, g, f"start:{name}")
            scored.append((s, name, g))
        scored.sort(key=lambda t: t[0])
        use_rho = o.rho_range is not None
        lo_r, hi_r = (np.log(o.rho_range[0]), np.log(o.rho_range[1])) if use_rho else (0, 0)
        for _s0, name, g0 in scored[:2]:
            self.phase = f"μ={mu:.4g} Nelder–Mead from {name}"
            x0 = np.log(g0)
            if use_rho:
                x0 = np.append(x0, np.clip(np.log(rho), lo_r, hi_r))

            def f(x, name=name, dim_g=len(g0)):
                lg = np.clip(x[:dim_g], -12.0, 12.0)
                r = float(np.exp(np.clip(x[-1], lo_r, hi_r))) if use_rho else rho
                return self.evaluate(mu, r, np.exp(lg), f"nm:{name}")

            dim = x0.size
            simplex = np.vstack([x0] + [x0 + 0.7 * np.eye(dim)[i] for i in range(dim)])
            res = minimize(f, x0, method="Nelder-Mead",
                           options={"maxfev": maxfev, "initial_simplex": simplex,
                                    "xatol": 1e-3, "fatol": 1e-4})
            del res

    def _certified_at(self, mu: float) -> bool:
        b = self.best_cert
        return b is not None and b[4] == mu


def tune_design(
    A,
    B,
    mu: float,
    rho: float,
    mu_range: tuple[float, float] | None = None,
    rho_range: tuple[float, float] | None = None,
    budget: float = DEFAULT_BUDGET,
    seed: int = 0,
    max_evaluations: int | None = None,
    reserve_checks: int = 0,
    progress: Callable[[dict], None] | None = None,
    start: dict | None = None,
    **options,
) -> TuneResult:
    """Find a design whose consistent discretization is certified (Theorem 5).

    Searches the family of solutions of the linear matrix inequality (10) (and μ in
    ``mu_range``, ρ in ``rho_range`` when given) for the smallest k* and then the
    largest margin of the certificate, as described in the module docstring. ``options``
    are further :class:`TuneOptions` fields (``k_max``, ``delta_points``,
    ``sphere_points``, ``delta_min_fraction``, ``coarse_delta_points``, ...).
    ``progress(status)`` is called after each evaluation with a dict (evaluations, mu,
    certified, kstar, margin, best_mu, phase). ``start``: keyword arguments of
    :func:`homdisc_cli.synthesis.design.design_controller` for the starting design (``X``, ``Y``,
    ``objective``, ``method``, ``normalization``; default: the SDP, default objective).

    Returns a :class:`TuneResult`; its ``design`` is never worse (in the full-grid score)
    than the starting design. Raises :class:`HomdiscError` for bad input.

    Parameters
    ----------
    A : array_like
        (n, n) plant matrix.
    B : array_like
        (n, 1) input matrix.
    mu : float
        The spec's μ (the start, and the value kept without ``mu_range``).
    rho : float
        The spec's ρ.
    mu_range, rho_range : tuple of float, optional
        [lo, hi] searched for μ and ρ (None: fixed).
    budget : float, optional
        Wall-clock deadline in seconds, final full-grid checks included.
    seed : int, optional
        Seed of the sphere samples and of the search's random restarts.
    max_evaluations : int, optional
        At most this many objective evaluations (None: the deadline alone limits the
        search). When this count stops the search the result is the same on any machine.
    reserve_checks : int, optional
        Full-grid checks to keep time for at the end.
    progress : callable, optional
        Called after each evaluation with a status dict.
    start : dict, optional
        Keyword arguments of the starting design (default: the SDP).
    **options
        Further :class:`TuneOptions` fields (``k_max``, ``delta_points``, ...).
    """
    from ..certificate import certify_design

    t0 = time.perf_counter()
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    if B.shape[1] != 1:
        raise HomdiscError("tune: single input only (multi-input specs are tuned per block)")
    mu, rho = float(mu), float(rho)
    if max_evaluations is not None and not (isinstance(max_evaluations, int | np.integer)
                                            and max_evaluations >= 1):
        raise HomdiscError(f"tune.max_evaluations: must be an integer >= 1 (got "
                           f"{max_evaluations!r})")
    opts = TuneOptions(mu_range=mu_range, rho_range=rho_range, budget=float(budget),
                       seed=int(seed), max_evaluations=None if max_evaluations is None
                       else int(max_evaluations), **options)
    for name, rng in (("tune.mu", mu_range), ("tune.rho", rho_range)):
        if rng is not None:
            lo, hi = map(float, rng)
            if not lo <= hi:
                raise HomdiscError(f"{name}: the range must have lo <= hi (got [{lo}, {hi}])")
    if mu_range is not None and not (mu_range[0] <= mu <= mu_range[1]):
        raise HomdiscError(f"tune.mu: the spec's mu = {mu} lies outside the range {list(mu_range)}")
    if rho_range is not None and not (rho_range[0] <= rho <= rho_range[1]):
        raise HomdiscError(
            f"tune.rho: the spec's rho = {rho} lies outside the range {list(rho_range)}")
    if not budget > 0:
        raise HomdiscError(f"tune.budget: must be > 0 seconds (got {budget})")

    # the starting point everything is compared with: the default design
    d_start = design_controller(A, B, mu, rho, **(start or {}))
    t_full = time.perf_counter()
    c_start = certify_design(d_start, delta_points=opts.delta_points,
                             sphere_points=opts.sphere_points, k_max=opts.k_max,
                             seed=opts.certify_seed, delta_min_fraction=opts.delta_min_fraction)
    s_start, _ = _full_score(c_start)
    start = {"kstar": c_start.kstar, "worst": c_start.kstar_worst, "margin": c_start.margin,
             "score": s_start, "objective": d_start.objective, "source": d_start.source,
             "mu": mu, "rho": rho}

    full_s = time.perf_counter() - t_full
    # the search ends early enough for what follows it: possibly one more full-grid
    # check of the best design here, and the caller's final check (``reserve_checks``)
    S = _Search(A, B, opts, progress, t0 + opts.budget - (1 + reserve_checks) * full_s)
    S.full_s = full_s
    S.mu0 = mu
    if c_start.holds:
        S.best_cert = ((0.0, s_start), d_start, c_start, design_gamma(d_start), mu, rho)
    S.full_checks = 0
    mu_tried = []
    stopped = None
    try:
        if not c_start.holds:
            ok = S.at_mu(mu, rho, opts.maxfev, 0.5 if mu_range is not None else 1.0)
            mu_tried.append({"mu": mu, "certified": ok})
            if not ok and mu_range is not None:
                # the end of the range farthest from the spec's μ first (certification is
                # easier nearer 0), then bisection toward the spec's μ: the nearest μ
                # that certifies (to the resolution the budget allows)
                ends = [v for v in (mu_range[0], mu_range[1]) if abs(v - mu) > _C.ROUNDOFF_RTOL]
                far = max(ends, key=lambda v: abs(v - mu)) if ends else None
                if far is not None and far != 0.0 and _mu_allowed(A, B, far):
                    ok = S.at_mu(far, rho, max(opts.maxfev // 2, 10), 0.5)
                    mu_tried.append({"mu": far, "certified": ok})
                    if ok:
                        a, b = mu, far  # a fails, b certifies
                        for _ in range(opts.mu_bisect):
                            mid = 0.5 * (a + b)
                            okm = S.at_mu(mid, rho, max(opts.maxfev // 2, 10), 0.4)
                            mu_tried.append({"mu": mid, "certified": okm})
                            a, b = (a, mid) if okm else (mid, b)
    except _EvaluationBudget:
        stopped = "evaluations"
    except _Budget:
        stopped = "time"

    if S.best_cert is not None:
        _, d, cert, g, m_b, r_b = S.best_cert
        certified = True
    else:
        certified = False
        # the best design reached (coarse score), compared with the start on the full grid
        d, cert, g, m_b, r_b = d_start, c_start, design_gamma(d_start), mu, rho
        room = t0 + opts.budget - reserve_checks * S.full_s - time.perf_counter()
        better = S.best is not None and S.best[0] < s_start
        if better and room < S.full_s and opts.max_evaluations is not None:
            stopped = "time"  # the deadline, not the evaluation count, decided what follows
        if better and room >= S.full_s:
            _, d2, g2, m2, r2 = S.best
            c2 = certify_design(d2, delta_points=opts.delta_points,
                                sphere_points=opts.sphere_points, k_max=opts.k_max,
                                seed=opts.certify_seed,
                                delta_min_fraction=opts.delta_min_fraction)
            s2, _ = _full_score(c2)
            if s2 < s_start:
                d, cert, g, m_b, r_b = d2, c2, g2, m2, r2
    return TuneResult(
        design=d, certificate=cert, certified=certified, mu=m_b, rho=r_b, gamma=np.asarray(g),
        start=start, nearest_mu=m_b if certified else None, trace=S.trace,
        evaluations=len(S.trace), full_checks=S.full_checks,
        wall_s=time.perf_counter() - t0, stopped_by=stopped, mu_tried=mu_tried,
        max_evaluations=opts.max_evaluations,
    )


def _mu_allowed(A, B, mu: float) -> bool:
    try:
        design_controller(A, B, mu, 1.0, method="block")
        return True
    except DesignError:
        return False
