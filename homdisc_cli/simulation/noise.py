"""Additive perturbations q_p and measurement noise q_m (the perturbed loops of Theorems 6 and 7).

    x' = A x + B u + q_p(t),    u = ũ_h(x(t_k) + q_m(t_k))    on [t_k, t_{k+1}).

A :class:`Signal` is one of (every kind acts on every state component):

- ``none``: zero;
- ``uniform``: i.i.d. uniform in [−amplitude, amplitude], one value per component and
  per sample, held constant on [t_k, t_{k+1});
- ``sinusoid``: amplitude · sin(frequency · t + phase) (frequency in rad/s), the same on
  every component, continuous in t;
- ``gaussian``: i.i.d. normal(0, std) clipped to [−clip, clip] (default clip 3·std),
  held per sample like ``uniform``.

Seeding: the random stream of a signal is ``default_rng(SeedSequence(seed,
spawn_key=(role,)))`` with role 0 for the perturbation and 1 for the measurement
noise, so the same spec repeats bit for bit, and the two signals are independent
even when they share a seed. Values are drawn sample by sample in row-major order
(k, component), so the first K samples do not depend on the horizon. Realisation i > 0
of a Monte Carlo study (``simulate --runs``) uses ``spawn_key=(role, i)``.

The one-sample effect of q_p on the zero-order-hold model,
``w_k = ∫₀ʰ e^{A(h−τ)} q_p(t_k+τ) dτ``, is computed exactly by
:class:`PerturbationEffect`: ``(∫₀ʰ e^{As} ds) q_k`` for held signals, and for the
sinusoid, with θ_k = ω t_k + φ and 1 the all-ones vector,
``w_k = a [sin θ_k · C(h) + cos θ_k · S(h)] 1`` where the columns
``C(τ) = ∫₀^τ e^{A(τ−s)} cos(ωs) ds 1`` and ``−S(τ) = −∫₀^τ e^{A(τ−s)} sin(ωs) ds 1``
are read off one expm of the augmented matrix [[A, 1, 0], [0, 0, −ω], [0, ω, 0]]
(the oscillator (c, s)' = (−ωs, ωc) started at (1, 0) and (0, 1)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..core.sampled import zoh_integral
from ..errors import SpecError
from ..registry import NOISE_KINDS, check_name

KINDS = NOISE_KINDS
ROLE_PERTURBATION = 0
ROLE_MEASUREMENT = 1

__all__ = [
    "KINDS",
    "Signal",
    "signal_from_spec",
    "PerturbationEffect",
    "ROLE_PERTURBATION",
    "ROLE_MEASUREMENT",
]


@dataclass(frozen=True)
class Signal:
    """A perturbation or measurement-noise signal (see the module docstring).

    Parameters
    ----------
    kind : str
        ``none``, ``uniform``, ``sinusoid`` or ``gaussian``.
    amplitude : float
        Half-width of ``uniform``, amplitude of ``sinusoid`` (≥ 0).
    frequency : float
        Angular frequency of ``sinusoid`` in rad/s (≥ 0).
    phase : float
        Phase of ``sinusoid`` (rad).
    std : float
        Standard deviation of ``gaussian`` (≥ 0).
    clip : float, optional
        Clip level of ``gaussian`` (default 3·std).
    seed : int
        Seed of the random kinds.
    role : int
        :data:`ROLE_PERTURBATION` or :data:`ROLE_MEASUREMENT` (independent streams).
    run : int
        Realisation index of a Monte Carlo study: run 0 is the spec's own stream, run i > 0
        an independent one (:meth:`for_run`).

    Raises
    ------
    SpecError
        For an unknown kind or a negative / non-finite parameter.

    Examples
    --------
    >>> Signal(kind="uniform", amplitude=0.1, seed=1).sequence(2, 3, 0.01).shape
    (2, 3)
    """

    kind: str = "none"
    amplitude: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0
    std: float = 0.0
    clip: float | None = None
    seed: int = 0
    role: int = ROLE_PERTURBATION
    run: int = 0

    def __post_init__(self):
        check_name(self.kind, NOISE_KINDS, "kind", field="noise.kind")
        for f in ("amplitude", "frequency", "phase", "std"):
            v = getattr(self, f)
            if not math.isfinite(v):
                raise SpecError(f"noise.{f}: must be finite (got {v})")
        if self.amplitude < 0 or self.std < 0 or self.frequency < 0:
            raise SpecError("noise: amplitude, std and frequency must be >= 0")
        if self.clip is not None and not self.clip > 0:
            raise SpecError(f"noise.clip: must be > 0 (got {self.clip})")

    # ------------------------------------------------------------ properties
    @property
    def is_zero(self) -> bool:
        """True when the signal is identically zero."""
        if self.kind == "none":
            return True
        if self.kind == "gaussian":
            return self.std == 0.0
        return self.amplitude == 0.0

    @property
    def held(self) -> bool:
        """Piecewise constant on sample intervals (none, uniform, gaussian)."""
        return self.kind != "sinusoid"

    @property
    def clip_value(self) -> float:
        return self.clip if self.clip is not None else 3.0 * self.std

    def describe(self) -> dict:
        """The parameters that matter for this kind, as a JSON-ready dict.

        Returns
        -------
        dict
        """
        d = {"kind": self.kind}
        if self.kind in ("uniform", "sinusoid"):
            d["amplitude"] = self.amplitude
        if self.kind == "sinusoid":
            d["frequency"] = self.frequency
            d["phase"] = self.phase
        if self.kind == "gaussian":
            d["std"] = self.std
            d["clip"] = self.clip_value
        if self.kind in ("uniform", "gaussian"):
            d["seed"] = self.seed
        return d

    # ------------------------------------------------------------ values
    def rng(self) -> np.random.Generator:
        """A fresh generator of this signal's stream (seed and role).

        Returns
        -------
        numpy.random.Generator
        """
        key = (self.role,) if self.run == 0 else (self.role, self.run)
        return np.random.default_rng(np.random.SeedSequence(self.seed, spawn_key=key))

    def for_run(self, run: int) -> Signal:
        """The same signal in realisation ``run`` of a Monte Carlo study (run 0 = this one).

        Parameters
        ----------
        run : int
            Realisation index ≥ 0.

        Returns
        -------
        Signal
        """
        from dataclasses import replace

        return replace(self, run=int(run))

    def sequence(self, K: int, n: int, h: float) -> np.ndarray:
        """q(t_k), k = 0..K−1 (t_k = k h). Deterministic in the seed.

        Parameters
        ----------
        K : int
            Number of samples.
        n : int
            Number of state components.
        h : float
            Sampling period.

        Returns
        -------
        ndarray
            (K, n).
        """
        K, n = int(K), int(n)
        if self.is_zero:
            return np.zeros((K, n))
        if self.kind == "uniform":
            a = self.amplitude
            if math.isfinite(2.0 * a):
                return self.rng().uniform(-a, a, size=(K, n))
            # the width 2a overflows (a near the largest double): scale unit samples
            return a * self.rng().uniform(-1.0, 1.0, size=(K, n))
        if self.kind == "gaussian":
            c = self.clip_value
            return np.clip(self.rng().normal(0.0, self.std, size=(K, n)), -c, c)
        return self.sinusoid_at(np.arange(K) * float(h), n)

    def sinusoid_at(self, t, n: int) -> np.ndarray:
        """Value of a sinusoid at time(s) t.

        Parameters
        ----------
        t : float or array_like
            Time(s).
        n : int
            Number of state components.

        Returns
        -------
        ndarray
            (n,) for a scalar t, (len(t), n) for an array.
        """
        v = self.amplitude * np.sin(self.frequency * np.asarray(t, dtype=float) + self.phase)
        return np.multiply.outer(v, np.ones(n))


def signal_from_spec(sig, role: int) -> Signal | None:
    """Build a :class:`Signal` from a ``config.NoiseSignal``.

    Parameters
    ----------
    sig : NoiseSignal or None
        The spec's signal section.
    role : int
        :data:`ROLE_PERTURBATION` or :data:`ROLE_MEASUREMENT`.

    Returns
    -------
    Signal or None
        None when ``sig`` is None or the signal is identically zero.
    """
    if sig is None:
        return None
    s = Signal(
        kind=sig.kind,
        amplitude=float(sig.amplitude or 0.0),
        frequency=float(sig.frequency or 0.0),
        phase=float(sig.phase or 0.0),
        std=float(sig.std or 0.0),
        clip=None if sig.clip is None else float(sig.clip),
        seed=int(sig.seed or 0),
        role=role,
    )
    return None if s.is_zero else s


class PerturbationEffect:
    """Exact effect of q_p over (parts of) one sample interval for the plant x' = Ax + q_p.

    ``w(tau, k)`` = ∫₀^τ e^{A(τ−s)} q_p(t_k + s) ds for the τ given at construction
    (the full period h, plus any inter-sample offsets).

    Parameters
    ----------
    A : array_like
        (n, n) state matrix.
    signal : Signal
        The perturbation q_p.
    h : float
        Sampling period.
    taus : sequence of float
        Extra offsets τ ∈ (0, h) (dense output inside the sample interval).
    """

    def __init__(self, A, signal: Signal, h: float, taus=(), direction=None):
        """``direction``: the state direction e of a sinusoid, q_p(t) = a sin(ωt + φ) e
        (default: all ones, the same on every state; E·1 for a perturbation entering
        through a matrix E). Held signals arrive already in state coordinates."""
        A = np.asarray(A, dtype=float)
        self.A, self.signal, self.h, self.n = A, signal, float(h), A.shape[0]
        self.taus = np.concatenate([[self.h], np.asarray(taus, dtype=float)])
        n = self.n
        if signal.held:
            # Γ(τ) = ∫₀^τ e^{As} ds (the zero-order hold of an additive input)
            self.G = np.stack([zoh_integral(A, t) for t in self.taus])  # (J+1, n, n)
        else:
            w = signal.frequency
            M = np.zeros((n + 2, n + 2))
            M[:n, :n] = A
            M[:n, n] = 1.0 if direction is None else np.asarray(direction, dtype=float)
            M[n, n + 1], M[n + 1, n] = -w, w
            # columns: response to (c, s)(0) = (1, 0) -> C(τ)1 ; (0, 1) -> −S(τ)1
            self.CS = np.stack([expm(M * t)[:n, n:] for t in self.taus])  # (J+1, n, 2)

    def effects(self, q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """w for every sample k and every τ.

        Parameters
        ----------
        q : ndarray
            (K, n) the held values q_k (ignored for a sinusoid).
        t : ndarray
            (K,) the sample times t_k.

        Returns
        -------
        ndarray
            (K, J+1, n); index 0 along the second axis is τ = h (the full sample).
        """
        if self.signal.held:
            return np.einsum("jab,kb->kja", self.G, q)
        th = self.signal.frequency * np.asarray(t, dtype=float) + self.signal.phase
        # q(t_k + s) = a (sin θ_k cos ωs + cos θ_k sin ωs); the columns are C1 and −S1
        coef = self.signal.amplitude * np.stack([np.sin(th), -np.cos(th)], axis=1)  # (K, 2)
        return np.einsum("jab,kb->kja", self.CS, coef)
