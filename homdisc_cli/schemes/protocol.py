"""The contract every sampled-time scheme implements (single- and multi-input).

A *scheme* turns the measured state x_k = x(t_k) into the input u_k held on
[t_k, t_k + h) (zero-order hold). ``simulate.simulate`` and ``homdisc simulate`` accept
any object that implements :class:`Scheme`; the built-in ones are made by
``sampling.make_scheme`` (single input, Assumption 1) and ``schemes.multi.make_multi_scheme``
(one single-input scheme per block, Assumption 2), for the names of
``registry.SCHEMES``.

Like scipy's ``OdeSolver`` base class, this docstring is the extension contract. A scheme
must provide

- ``name`` (str): the registry name, used for file names and report columns;
- ``h`` (float): the sampling period it was built for;
- ``stateful`` (bool): True when ``control`` depends on earlier calls (the ``full`` scheme
  emits the n inputs of a block computed at the block's first sample); then ``batch``
  raises and the simulator calls ``reset()`` before each trajectory;
- ``exact_flow`` (bool): True for a sampling-free reference (``continuous``), which must
  then also implement :class:`ExactFlowScheme`: the simulator propagates it with
  ``advance`` instead of the zero-order hold;
- ``reset()``: forget any internal state;
- ``control(x)``: one state, shape (n,) -> input, shape (m,);
- ``batch(X)``: states, shape (N, n) -> inputs, shape (N, m), for a stateless scheme;
- ``batch_stepper()``: a fresh function ``step(X) -> U`` that gives the inputs of N
  trajectories advanced together, called once per sample in time order (stateless
  schemes return ``batch``; the ``full`` scheme keeps its n-input windows per trajectory).
  Used by the Monte Carlo simulator (:mod:`homdisc_cli.simulation.montecarlo`);
- ``vector_advance`` (exact-flow schemes): True when ``advance(tau, X)`` also takes a batch
  (N, n) (else the Monte Carlo simulator runs such a scheme trajectory by trajectory);
- ``control1(x)`` (optional, single input): ``control`` for x a list of n floats, returning
  a float; with it the simulator steps a plant of order n ≤ 8 in plain floats (no numpy
  call per sample). It must give the same input as ``control`` (to rounding).

Subclassing :class:`Scheme` explicitly (as ``sampling.SingleInputScheme`` and the ``multi`` schemes
do) documents the intent; a structural match is enough for ``isinstance`` checks.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["Scheme", "ExactFlowScheme"]


@runtime_checkable
class Scheme(Protocol):
    """A sampled-time controller (see the module docstring for the contract)."""

    name: str
    h: float
    stateful: bool
    exact_flow: bool

    def reset(self) -> None:
        """Forget any internal state (start of a new trajectory)."""

    def control(self, x: np.ndarray) -> np.ndarray:
        """The input u_k for the measured state.

        Parameters
        ----------
        x : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (m,)
        """
        ...

    def batch(self, X: np.ndarray) -> np.ndarray:
        """Inputs for many states. Raises for a stateful scheme.

        Parameters
        ----------
        X : ndarray, shape (N, n)

        Returns
        -------
        ndarray, shape (N, m)
        """
        ...

    def batch_stepper(self):
        """A fresh per-sample input function for N trajectories advanced together.

        Returns
        -------
        callable
            ``step(X)``: (N, n) measured states at this sample -> (N, m) inputs.
        """
        ...


@runtime_checkable
class ExactFlowScheme(Scheme, Protocol):
    """A sampling-free reference (``exact_flow`` True): the closed loop itself."""

    def continuous(self, x: np.ndarray) -> np.ndarray:
        """The continuous-time control u(x) for one state.

        Parameters
        ----------
        x : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (m,)
        """
        ...

    def advance(self, tau: float, x: np.ndarray) -> np.ndarray:
        """The closed-loop state ``tau`` after the state ``x``.

        Parameters
        ----------
        tau : float
        x : ndarray, shape (n,)

        Returns
        -------
        ndarray, shape (n,)
        """
        ...
