"""Refinement of the grid certificate off the grid: local maximization of ‖Θ_k(δ, v)v‖_d
over (δ, v) from the worst grid points. No I/O.

The grid value max over a finite (δ, v) set is a lower bound of the true worst case; the
refinement climbs from the worst grid points with Nelder–Mead (scipy) in the variables
(ln δ, g) with v = P^{−1/2}g/|g| on the unit P-sphere (a smooth, unconstrained
parameterization) and δ clipped to the grid's range. Each evaluation is one trajectory
of the certificate's own kernel (the same formulas as the grid), so the refined value is
the grid computation at a better point, never a different model.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import constants as _C
from .kernel import _Kernel, _trajectories

__all__ = [
    "REFINE_STARTS",
    "REFINE_MAXFEV",
    "Refiner",
    "starting_points",
]

#: starting points per k (the worst grid δ rows with distinct sample directions)
REFINE_STARTS = 3
#: function evaluations per start (bounded cost: one kernel step per evaluation)
REFINE_MAXFEV = 160
#: Nelder–Mead's stopping tolerances (in the unconstrained coordinates and in ‖Θ_k v‖_d)
REFINE_XATOL, REFINE_FATOL = 1e-6, 1e-9


class Refiner:
    """Evaluates ‖Θ_k(δ, v)v‖_d at single points with the certificate kernel.

    Parameters
    ----------
    design, flow, base
        As in :func:`~homdisc_cli.certificate.certify_design`.
    delta_lo, delta_hi : float
        The grid's δ range (units of ĥ).
    """

    def __init__(self, design, flow, base, delta_lo: float, delta_hi: float):
        self.design, self.flow, self.base = design, flow, base
        self.lo, self.hi = math.log(delta_lo), math.log(delta_hi)
        P = np.asarray(design.dil.P, dtype=float)
        w, U = np.linalg.eigh(0.5 * (P + P.T))
        self.Pmh = (U / np.sqrt(w)) @ U.T
        self.Ph = (U * np.sqrt(w)) @ U.T
        self.P = P
        self.evaluations = 0

    def v_of(self, g: np.ndarray) -> np.ndarray:
        """The point of the unit sphere of coordinates ``g``.

        Parameters
        ----------
        g : ndarray
            (n,) unconstrained coordinates; the point of the unit sphere is their
            normalization.
        """
        v = self.Pmh @ g
        return v / math.sqrt(float(v @ self.P @ v))

    def delta_of(self, t: float) -> float:
        """The δ of coordinate ``t``.

        Parameters
        ----------
        t : float
            Unconstrained coordinate of δ; mapped into (0, r*].
        """
        return math.exp(min(max(t, self.lo), self.hi))

    def values(self, deltas: np.ndarray, V: np.ndarray, k: int) -> np.ndarray:
        """‖Θ_k(δ_i, v_i)v_i‖_d for pairs (δ_i, v_i): one kernel row per δ_i, the diagonal.

        Parameters
        ----------
        deltas : ndarray
            (N,) normalized steps.
        V : ndarray
            (N, n) start points on the unit sphere.
        k : int
            Number of steps.
        """
        ker = _Kernel(self.design, self.flow, self.base, np.asarray(deltas, dtype=float))
        cw = np.asarray(V, dtype=float) @ ker.Vinv.T  # one sample per δ row
        worst, _ = _trajectories(ker, np.zeros((0, self.design.n)), cw, k)
        self.evaluations += len(deltas)
        return worst[k - 1].copy()

    def maximize(self, k: int, starts: list[tuple[float, np.ndarray]]) -> dict:
        """The largest ‖Θ_k v‖_d found from ``starts`` [(δ, v)]: {k, worst, delta, v}.

        Parameters
        ----------
        k : int
            Number of steps.
        starts : list of (float, ndarray)
            Starting pairs (δ, v).
        """
        from scipy.optimize import minimize

        best = None
        for d0, v0 in starts:
            x0 = np.concatenate([[math.log(d0)], self.Ph @ np.asarray(v0, dtype=float)])

            def f(x):
                val = float(self.values(np.array([self.delta_of(x[0])]),
                                        self.v_of(x[1:])[None], k)[0])
                return -val if math.isfinite(val) else -_C.HUGE

            f0 = f(x0)
            # initial simplex: 0.1 in ln δ and 0.1 (relative) in each direction of g
            n1 = x0.size
            simplex = np.tile(x0, (n1 + 1, 1))
            simplex[1, 0] += 0.1
            gn = float(np.linalg.norm(x0[1:]))
            for i in range(1, n1):
                simplex[i + 1, i] += 0.1 * gn
            res = minimize(f, x0, method="Nelder-Mead",
                           options=dict(maxfev=REFINE_MAXFEV, xatol=REFINE_XATOL,
                                        fatol=REFINE_FATOL, initial_simplex=simplex))
            xb, fb = (res.x, float(res.fun)) if float(res.fun) <= f0 else (x0, f0)
            cand = {"k": int(k), "worst": -fb, "delta": self.delta_of(xb[0]),
                    "v": [float(c) for c in self.v_of(xb[1:])]}
            if best is None or cand["worst"] > best["worst"]:
                best = cand
        return best


def starting_points(worst_row: np.ndarray, arg_row: np.ndarray, deltas: np.ndarray,
                    samples: np.ndarray, extra: np.ndarray | None,
                    count: int = REFINE_STARTS) -> list[tuple[float, np.ndarray]]:
    """The ``count`` worst grid δ rows of one k (interior local maxima of the row first), each with
    its worst sample direction (``arg_row``: index into samples, or the extra per-δ point).

    Parameters
    ----------
    worst_row : ndarray
        Worst value per δ of the grid.
    arg_row : ndarray
        Index of the worst sample per δ.
    deltas : ndarray
        The δ grid.
    samples : ndarray
        (S, n) sphere samples.
    extra : ndarray or None
        Extra start vectors (the kept hard directions).
    count : int, optional
        Number of starting points.
    """
    w = np.where(np.isfinite(worst_row), worst_row, -np.inf)
    D = w.size
    # interior local maxima first: at the grid's lower end ‖Θ_k v‖_d → 1 for every design
    # as δ → 0 (the grid's cutoff, measured by the normalized margin instead)
    peaks = [j for j in range(1, D) if w[j] >= w[j - 1] and (j == D - 1 or w[j] >= w[j + 1])]
    order = sorted(peaks, key=lambda j: -w[j])
    rest = [j for j in np.argsort(-w) if j not in order]
    out = []
    for j in (order + rest)[:count]:
        a = int(arg_row[j])
        v = samples[a] if a < len(samples) else extra[j]
        out.append((float(deltas[j]), np.asarray(v, dtype=float)))
    return out
