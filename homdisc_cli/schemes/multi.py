"""The sampled-time schemes of a multi-input plant under Assumption 2 (Corollaries 2, 3).

Each input u_i uses only x_i and the block's own A_i, B_i, W_{h,i}, Q_{n_i h,i}
(``consistent``: equation (40), ``full``: equation (39), ``explicit``: u_i(x_i) held over
the sample, ``semi_implicit``: the per-block HCS comparator); ``continuous`` is the
sampling-free coupled closed loop (exact by Q_τ for every block that is not driven at the
moment, an accurate ODE integration otherwise). The design is
:class:`~homdisc_cli.synthesis.multi.MultiDesign`. Numeric, no I/O.
"""

from __future__ import annotations

import numpy as np

from ..errors import DesignError, HomdiscError
from ..registry import MULTI_SCHEMES, SAMPLER_SCHEMES, check_name
from ..synthesis.multi import MultiDesign
from .protocol import ExactFlowScheme, Scheme

__all__ = ["MultiScheme", "MultiContinuous", "make_multi_scheme"]

#: tolerances of the ODE integration of the coupled continuous loop (blocks driven by others)
ODE_RTOL, ODE_ATOL = 1e-10, 1e-14


class MultiScheme(Scheme):
    """u = (u_1(x_1), …, u_m(x_m)) with one single-input scheme per block (docs/theory.md,
    section 12).

    Implements :class:`homdisc_cli.schemes.protocol.Scheme`: ``name``, ``h``, ``stateful``,
    ``reset()``,
    ``control(x)`` (one state (n,) -> (m,), in the user's coordinates and input order),
    ``batch(X)`` for stateless schemes, ``exact_flow`` (False), and ``subschemes``.
    """

    exact_flow = False

    def __init__(self, name: str, md: MultiDesign, h: float, samplers=None):
        from .sampling import Sampler, make_scheme

        check_name(name, [s for s in MULTI_SCHEMES if s != "continuous"],
                   "multi-input scheme", error=DesignError)
        if not h > 0:
            raise DesignError(f"h: sampling period must be > 0 (got {h})")
        self.name, self.md, self.h = name, md, float(h)
        self.stateful = name == "full"
        if samplers is None and name in SAMPLER_SCHEMES:
            samplers = []
            for i, d in enumerate(md.designs):
                try:
                    samplers.append(Sampler(d, h))
                except HomdiscError as exc:
                    raise type(exc)(f"block {i + 1}: {exc}") from exc
        self.samplers = samplers
        self.subschemes = [
            make_scheme(name, d, h, None if samplers is None else samplers[i])
            for i, d in enumerate(md.designs)
        ]

    def reset(self):
        for s in self.subschemes:
            s.reset()

    def _z(self, x):
        tf = self.md.transform
        return x if tf is None else tf.to_z(x)

    def _u(self, uz):
        tf = self.md.transform
        return uz if tf is None else tf.u_to_x(uz)

    def control(self, x):
        """The inputs u_k for one measured state.

        Parameters
        ----------
        x : ndarray, shape (n,)
            The state in the user's coordinates.

        Returns
        -------
        ndarray, shape (m,)
            The inputs in the user's input order.
        """
        z = self._z(np.asarray(x, dtype=float))
        uz = np.concatenate(
            [np.atleast_1d(sc.control(z[s])) for sc, s in zip(self.subschemes, self.md.slices,
                                                                strict=True)]
        )
        return self._u(uz)

    def batch(self, X):
        """The inputs for many states (stateless schemes only).

        Parameters
        ----------
        X : ndarray, shape (N, n)

        Returns
        -------
        ndarray, shape (N, m)

        Raises
        ------
        DesignError
            For the stateful ``full`` scheme.
        """
        if self.stateful:
            raise DesignError("the full scheme is stateful; call control() sample by sample")
        Z = self._z(np.atleast_2d(np.asarray(X, dtype=float)))
        uz = np.column_stack(
            [sc.batch(Z[:, s]) for sc, s in zip(self.subschemes, self.md.slices, strict=True)]
        )
        return self._u(uz)

    def batch_stepper(self):
        """A fresh per-sample input function for N trajectories advanced together (one
        stepper per block; the ``full`` scheme keeps each block's n_i-input window).

        Returns
        -------
        callable
            ``step(X)``: (N, n) measured states (user's coordinates) -> (N, m) inputs.
        """
        steps = [sc.batch_stepper() for sc in self.subschemes]
        slices = self.md.slices

        def step(X):
            Z = self._z(np.atleast_2d(np.asarray(X, dtype=float)))
            return self._u(np.column_stack([f(Z[:, s]) for f, s in zip(steps, slices,
                                                                        strict=True)]))

        return step


class MultiContinuous(ExactFlowScheme):
    """Sampling-free closed loop of the coupled plant, u = (u_1(x_1), …, u_m(x_m)).
    Implements :class:`homdisc_cli.schemes.protocol.ExactFlowScheme`.

    ``advance(tau, x)`` propagates it: a block whose drivers are identically zero (all later
    blocks it is coupled to are at 0 and undriven themselves) follows its exact flow Q_τ
    (Corollary 1), so it reaches 0 exactly in finite time; the others are integrated
    together with scipy's DOP853 (rtol ``rtol``), the undriven blocks entering as exact flows.
    ``continuous(x)`` = ``control(x)`` = the continuous control u(x).
    """

    name = "continuous"
    exact_flow = True
    stateful = False
    vector_advance = False

    def __init__(self, md: MultiDesign, h: float | None = None, rtol: float = ODE_RTOL,
                 atol: float = ODE_ATOL):
        from ..core.flow import Flow

        if any(d.mu == 0 for d in md.designs):
            raise DesignError("the continuous reference needs mu_i != 0 in every block")
        self.md, self.h = md, h
        self.flows = [Flow(d) for d in md.designs]
        self.rtol, self.atol = rtol, atol
        self.ode_steps = 0  # number of advance() calls that needed the ODE solver

    def reset(self):
        pass

    def _uz(self, z):
        from ..core.control import continuous_control1

        return np.concatenate(
            [np.atleast_1d(continuous_control1(d, z[s])) for d, s in zip(self.md.designs,
                                                                         self.md.slices,
                                                                         strict=True)]
        )

    def continuous(self, x):
        """The continuous control u(x) = (u_1(x_1), …, u_m(x_m)).

        Parameters
        ----------
        x : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (m,)
        """
        x = np.asarray(x, dtype=float)
        tf = self.md.transform
        z = x if tf is None else tf.to_z(x)
        uz = self._uz(z)
        return uz if tf is None else tf.u_to_x(uz)

    control = continuous

    def batch(self, X):
        """u(x) for many states.

        Parameters
        ----------
        X : ndarray, shape (N, n)

        Returns
        -------
        ndarray, shape (N, m)
        """
        return np.array([self.continuous(x) for x in np.atleast_2d(X)])

    def batch_stepper(self):
        """The per-sample input function u(x) for N trajectories (stateless).

        Returns
        -------
        callable
            ``step(X)``: (N, n) -> (N, m).
        """
        return self.batch

    def _free(self, z):
        """free[i]: block i is undriven on the whole step (see class docstring)."""
        md = self.md
        m = md.m
        free = [False] * m
        for i in range(m - 1, -1, -1):
            ok = True
            for j in range(i + 1, m):
                if np.any(md.coupling(i, j) != 0) and not (
                    free[j] and not np.any(z[md.slices[j]])
                ):
                    ok = False
                    break
            free[i] = ok
        return free

    def advance(self, tau, x):
        """State of the continuous coupled closed loop τ after x.

        Parameters
        ----------
        tau : float
            Time step (≥ 0).
        x : ndarray, shape (n,)
            The state, in the user's coordinates.

        Returns
        -------
        ndarray, shape (n,)

        Raises
        ------
        DesignError
            When the ODE solver fails on a driven block.
        """
        x = np.asarray(x, dtype=float)
        tf = self.md.transform
        z = x if tf is None else tf.to_z(x)
        z1 = self._advance_z(float(tau), z)
        return z1 if tf is None else tf.to_x(z1)

    def _advance_z(self, tau, z):
        md = self.md
        if tau <= 0:
            return z.copy()
        free = self._free(z)
        out = np.empty_like(z)
        for i, s in enumerate(md.slices):
            if free[i]:
                out[s] = self.flows[i].advance1(tau, z[s])
        driven = [i for i in range(md.m) if not free[i]]
        if not driven:
            return out
        from scipy.integrate import solve_ivp

        from ..core.control import continuous_control1

        self.ode_steps += 1
        idx = np.concatenate([np.arange(md.slices[i].start, md.slices[i].stop) for i in driven])
        free_idx = [i for i in range(md.m) if free[i]]
        z0 = z.copy()

        def full_state(t, y):
            zz = np.empty_like(z0)
            zz[idx] = y
            for i in free_idx:
                s = md.slices[i]
                zz[s] = self.flows[i].advance1(t, z0[s]) if t > 0 else z0[s]
            return zz

        def rhs(t, y):
            zz = full_state(t, y)
            dz = md.Az @ zz
            for i in driven:
                s = md.slices[i]
                dz[s] += md.Bz[s, i] * continuous_control1(md.designs[i], zz[s])[0]
            return dz[idx]

        scale = max(1.0, float(np.abs(z0).max()))
        sol = solve_ivp(rhs, (0.0, tau), z0[idx], method="DOP853", rtol=self.rtol,
                        atol=self.atol * scale)
        if not sol.success or not np.all(np.isfinite(sol.y[:, -1])):
            # the ODE solver gave up (the state left the float range): a divergence of this
            # run, reported by the simulator like the other schemes', not bad input
            out[:] = np.nan
            return out
        out[idx] = sol.y[:, -1]
        return out


def make_multi_scheme(name: str, md: MultiDesign, h: float, samplers=None):
    """Build multi-input scheme ``name`` (one of :data:`MULTI_SCHEMES`) for (md, h).

    Parameters
    ----------
    name : str
        The scheme name.
    md : MultiDesign
        The per-block designs.
    h : float
        Sampling period.
    samplers : list of sampling.Sampler, optional
        Per-block samplers to reuse (built when needed and not given).

    Returns
    -------
    MultiScheme or MultiContinuous
        An implementation of :class:`homdisc_cli.schemes.protocol.Scheme`.

    Raises
    ------
    DesignError
        Unknown name, or a block whose scheme cannot be built.
    """
    check_name(name, MULTI_SCHEMES, "multi-input scheme", error=DesignError)
    if name == "continuous":
        return MultiContinuous(md, h)
    return MultiScheme(name, md, h, samplers)
