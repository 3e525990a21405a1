"""Sampled-time implementations of the homogeneous controller (section "Discretization of
Homogeneous Control" of the paper).

- zero-order hold (equation (18)): A_h = e^{hA}, B_h = ∫₀ʰ e^{sA} B ds;
- W_h = [B_h, A_h B_h, …, A_h^{n−1} B_h] (equation (20));
- schemes: ``explicit`` (equation (41)), ``full`` (equation (21)), ``consistent``
  (equation (22)), ``semi_implicit`` (HCS Toolbox ``si_hpc``, a comparator),
  ``continuous`` (sampling-free reference, exact via Q_τ).

Everything that depends only on (design, h) is computed once in :class:`Sampler`.
"""

from __future__ import annotations

import math
import operator
from dataclasses import fields as dataclass_fields

import numpy as np

from ..core import constants as _C
from ..core.control import continuous_control, continuous_control1, gain_matrix
from ..core.flow import TAYLOR_TERMS, Flow, expm1_complex
from ..core.sampled import (  # re-exported (see __all__)
    ClosedLoopMatrices,
    closed_loop_matrices,
    controllability_Wh,
    w1_inverse,
    w1_solve_expB,
    zoh,
    zoh_integral,
)
from ..errors import DesignError
from ..registry import SAMPLER_SCHEMES, SCHEMES, check_name
from .protocol import Scheme as SchemeProtocol

#: the quadrature's weights must sum to 1 to this (a check of the tables, not a tolerance of u)
QUAD_WEIGHT_TOL = 1e-8

__all__ = [
    "ClosedLoopMatrices",
    "closed_loop_matrices",
    "controllability_Wh",
    "w1_inverse",
    "w1_solve_expB",
    "zoh",
    "zoh_integral",
    "Sampler",
    "SingleInputScheme",
    "ExplicitScheme",
    "ContinuousScheme",
    "ConsistentScheme",
    "FullScheme",
    "SemiImplicitScheme",
    "make_scheme",
]


class Sampler:
    """Everything of the consistent discretization that depends only on (design, h).

    Attributes: ``h``, ``tau`` (= nh), the :class:`ClosedLoopMatrices` fields (``Ah``,
    ``Bh``, ``Wh``, ``Wh_inv``, ``W1``, ``Ahn``, ``wn``, ``wnAhn``, ``Lh``, ``Fh``),
    ``flow``, ``hhat`` (ĥ), ``F_nilpotency_residual`` (‖F_hⁿ‖ in the P-norm).

    Parameters
    ----------
    design : Design
        A single-input design.
    h : float
        Sampling period, > 0.
    flow : Flow, optional
        The design's closed-form flow (built when not given).

    Raises
    ------
    DesignError
        For h ≤ 0, a multi-input design or a singular W_h.
    """

    def __init__(self, design, h: float, flow: Flow | None = None):
        if not h > 0:
            raise DesignError(f"h: sampling period must be > 0 (got {h})")
        if design.m != 1:
            raise DesignError("the full/consistent schemes are single-input; use "
                              "homdisc_cli.design_blocks and homdisc_cli.make_multi_scheme")
        self.design, self.h, self.n = design, float(h), design.n
        n = self.n
        with np.errstate(all="ignore"):  # a non-finite result is refused just below
            cl = closed_loop_matrices(design, self.h)
        for f in dataclass_fields(cl):
            setattr(self, f.name, getattr(cl, f.name))
        self.flow = flow if flow is not None else Flow(design)
        self.tau = n * self.h
        self.hhat = design.hhat
        if not all(np.all(np.isfinite(getattr(self, f))) for f in ("Fh", "Lh", "wn", "wnAhn")
                   if hasattr(self, f)):
            raise DesignError(
                f"h: the sampled plant at h = {self.h:g} is not representable in double "
                "precision (W_h⁻¹ overflows: h is far too small, or too large, for the "
                "plant's time scale); choose h nearer the plant's time constants")
        with np.errstate(all="ignore"):
            self.F_nilpotency_residual = design.dil.opnorm(np.linalg.matrix_power(self.Fh, n))
        # plain-Python tables of consistent_u1: with y = V z (Dilation.lognorm1_z),
        # e_nᵀW_h⁻¹ Q_τ(e^s) x = Re Σ_i a_i e^{λ_i σ} Σ_j Mc_ij e^{k_j ŝ} Σ_l R_jl z_l,
        # a = e_nᵀW_h⁻¹ V, Mc = V⁻¹ left, R = right V, k = −iω (Flow.expm_Atilde)
        dil, fl = design.dil, self.flow
        self._u1 = None
        self._u1_KV = (np.asarray(design.K, dtype=float)[0] @ dil.V).tolist()  # Ky = KV·z
        self._u1_Az = None if fl.Atilde_z is None else fl.Atilde_z.tolist()
        if dil.eigen_ok and dil.real:
            self._u1 = (
                (self.wn @ dil.V).tolist(),
                (dil.Vinv @ fl.left).astype(complex).tolist(),
                (fl.right @ dil.V).astype(complex).tolist(),
                [complex(-1j * o) for o in np.asarray(fl.om).tolist()],
                dil.lam.tolist(),
                self.wnAhn.tolist(),
                float(np.max(np.abs(dil.lam))),
            )
        # the cancellation-free form of the blocks (Flow.quad): by variation of constants
        # and W_h = d_*(ln h)W_1, W_h⁻¹(Q_{nh} − A_hⁿ)x = ∫_0^n W_1⁻¹e^{(n−σ)A}B u(x(hσ))dσ
        q = self.flow.quad
        self._mus_switch = -math.inf
        self._mu = float(design.mu)
        # μ < 0: a state with ln‖x‖_d below this has δ_eff ≥ 1 on the window nh (Q = 0, the
        # origin is reached), by a margin far above the rounding of μs + ln(|μ|ρτ): its
        # norm is not needed (Dilation.lognorm's ``below``); None for μ > 0
        self._s_stopped = None
        if self._mu < 0:
            sd = math.log(abs(self._mu) * design.rho * self.tau) / abs(self._mu)
            self._s_stopped = sd - _C.STOPPED_MARGIN * (1.0 + abs(sd))
        self.quad_G = None
        self.quad_delta = 0.0 if q is None else q.delta_switch  # the switching δ_eff
        if q is not None:
            self.quad_G = self._quad_weights(q)  # (q, n); every column sums to 1
            if not np.allclose(self.quad_G.sum(axis=0), 1.0, rtol=0, atol=QUAD_WEIGHT_TOL):
                raise DesignError("internal: the quadrature weights of W_h⁻¹(Q − A_hⁿ)x do "
                                  "not integrate 1 (too few nodes for n)")
            self._quad_g1 = self.quad_G[:, -1].tolist()
            self._quad_g_last = np.ascontiguousarray(self.quad_G[:, -1])
            self._quad1, self._e1 = q, 1.0 + float(design.mu)
            if self._u1 is not None:
                self._u1_Rm = [self._u1[2][j] for j in q.mode_index]
            self._mus_switch = q.mus_limit(self.tau)
            # consistent_u1 at small δ_eff: the fewer-node rules of ClosedLoopQuadrature.bands
            # (ln δ_eff limit, last-row weights, nodes), tried in order
            self._ln_coef = math.log(abs(design.mu) * design.rho * self.tau)
            self._quad_bands1 = [
                (lim, (n * w * w1_solve_expB(design, n * (1.0 - c))[:, -1]).tolist(), c.tolist())
                for lim, c, w in q.bands]

    def _quad_weights(self, q):
        """n·w_j·W_1⁻¹e^{(n−σ_j)A}B at the nodes σ_j = n·c_j of the quadrature ``q``."""
        n = self.n
        return n * q.weights[:, None] * w1_solve_expB(self.design, n * (1.0 - q.nodes))

    @property
    def _quad(self):
        """(t_j, weights ⊗ W_1⁻¹e^{(n−σ_j)A}B, K·left) read by the C exporter: the
        closed-loop quadrature with nodes also accurate where its single precision
        switches to it (:meth:`ClosedLoopQuadrature.single_precision`); None without one."""
        if self.flow.quad is None:
            return None
        q = self.flow.quad.single_precision()
        return self.tau * q.nodes, self._quad_weights(q), q.Kl

    def _quad_rows(self, s):
        """Mask of states (s = ln‖x‖_d) evaluated by the quadrature form: the switching rule
        of :class:`~homdisc_cli.core.flow.ClosedLoopQuadrature` for the window nh (a comparison
        on s; plain bool for a float s)."""
        if np.ndim(s) == 0:
            return math.isfinite(s) and self.design.mu * s <= self._mus_switch
        s = np.asarray(s, dtype=float)
        return np.isfinite(s) & (self.design.mu * s <= self._mus_switch)

    def _block_quad(self, s, y):
        """W_h⁻¹(Q_{nh}(e^s) − A_hⁿ)x by quadrature, for s (N,), y = d(−s)x (N, n) -> (N, n)
        (the weight rows sum to 1: ClosedLoopQuadrature.integrate_unit)."""
        return self.flow.quad.integrate_unit(self.tau, s, y, self.quad_G)

    def _block_quad1(self, s: float, y):
        """Single-state :meth:`_block_quad`: (n,)."""
        return self.flow.quad.integrate_unit(self.tau, np.array([s]), np.asarray(y)[None],
                                             self.quad_G)[0]

    # -------------------------------------------------------------- pieces
    def Qx(self, x):
        """Q_{nh}(‖x‖_d) x, the exact closed loop over the window nh.

        Parameters
        ----------
        x : array_like
            One state (n,) or a batch (N, n).

        Returns
        -------
        ndarray
            The shape of ``x``.
        """
        return self.flow.advance(self.tau, x)

    def consistent_u(self, x):
        """ũ_h(x) = e_nᵀW_h⁻¹(Q_{nh}(‖x‖_d) − A_h^n) x, the consistent control (equation (22)).

        States far from the time scale of the window nh use the cancellation-free
        quadrature form (:class:`~homdisc_cli.core.flow.ClosedLoopQuadrature`), the others the
        direct formula.

        Parameters
        ----------
        x : array_like
            One state (n,) or a batch (N, n).

        Returns
        -------
        float or ndarray
            ũ_h(x), (N,) for a batch.
        """
        return self._blocks(x, last_only=True)[0]

    def consistent_u_s(self, X, s0=None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`consistent_u` of a batch that also returns s = ln‖x‖_d, the norm's Newton
        iteration started from ``s0`` where finite (a start only: the result is the same to
        rounding; the batched counterpart of :meth:`consistent_u1_s`).

        Parameters
        ----------
        X : array_like
            (N, n) states.
        s0 : array_like, optional
            (N,) guesses of ln‖x‖_d (NaN: the usual start).

        Returns
        -------
        u : ndarray
            (N,) ũ_h(x).
        s : ndarray
            (N,) ln‖x‖_d; −inf for x = 0 and NaN where it was not needed (μ < 0 and the
            bracket of Theorem 1 shows δ_eff ≥ 1: the flow has stopped, ũ_h = −e_nᵀW_h⁻¹A_hⁿx).
        """
        return self._blocks(np.atleast_2d(np.asarray(X, dtype=float)), True, s0)

    def _blocks(self, x, last_only: bool, s0=None):
        """(blocks or their last row, s) for x (n,) or (N, n); see :meth:`consistent_u_s`."""
        x = np.asarray(x, dtype=float)
        X = np.atleast_2d(x)
        s, y = self.design.dil.lognorm(X, return_projection=True, s0=s0,
                                       below=self._s_stopped)
        q = self._quad_rows(s)
        if last_only:
            out = np.empty(X.shape[0])
        else:
            out = np.empty_like(X)
        nq = int(np.count_nonzero(q))
        if nq < q.size:  # the direct formula
            d = None if nq == 0 else ~q
            sd, yd, Xd = (s, y, X) if d is None else (s[d], y[d], X[d])
            if last_only and not np.isfinite(sd).any():  # x = 0 or the flow has stopped
                ud = -(Xd @ self.wnAhn)
            else:
                Qx = self.flow.advance_direct(self.tau, sd, yd)
                ud = (Qx @ self.wn - Xd @ self.wnAhn if last_only
                      else (Qx - Xd @ self.Ahn.T) @ self.Wh_inv.T)
            if d is None:
                out = ud
            else:
                out[d] = ud
        if nq:  # the quadrature form (only the last row's weights for ũ_h)
            sq, yq = (s, y) if nq == q.size else (s[q], y[q])
            if last_only:
                blk = self.flow.quad.integrate_unit(self.tau, sq, yq, self._quad_g_last)
            else:
                blk = self._block_quad(sq, yq)
            if nq == q.size:
                out = blk
            else:
                out[q] = blk
        return (out[0] if x.ndim == 1 else out), s

    def consistent_u1(self, x) -> float:
        """Single-state fast path of :meth:`consistent_u`: ũ_h(x) for x (n,) as a float.

        Plain-Python scalars (Dilation.lognorm1_z, Flow.shat1 and the small tables built in
        ``__init__``): no numpy call on the way; agrees with the batch path to rounding.
        Extreme scales (|σ|·max|λ| ≥ 600) and G_d without a real eigendecomposition go
        through Flow.advance1 (overflow-safe).

        Parameters
        ----------
        x : array_like
            One state (n,) (a list of floats is read as it is).

        Returns
        -------
        float
        """
        return self.consistent_u1_s(x)[0]

    def consistent_u1_s(self, x, s0: float | None = None) -> tuple[float, float]:
        """:meth:`consistent_u1` that also returns s = ln‖x‖_d, the norm's Newton iteration
        started from ``s0`` when it lies in the bracket (a start only: the result is the
        same to rounding; see Dilation.lognorm1_z).

        Parameters
        ----------
        x : array_like
            One state (n,) (a list of floats is read as it is).
        s0 : float, optional
            A guess of ln‖x‖_d.

        Returns
        -------
        (float, float)
            ũ_h(x) and ln‖x‖_d (−inf for x = 0; NaN where the path does not compute it).
        """
        t = self._u1
        if t is None:
            x = np.asarray(x, dtype=float)
            return float(self.wn @ self.flow.advance1(self.tau, x) - self.wnAhn @ x), math.nan
        a, Mc, R, k, lam, wl, lam_max = t
        mul = operator.mul
        if type(x) is np.ndarray and x.ndim == 1:
            xl = x.tolist()
        else:
            xl = x if type(x) is list else np.asarray(x, dtype=float).reshape(-1).tolist()
        lin = sum(map(mul, wl, xl))
        s, z = self.design.dil.lognorm1_z(xl, s0)
        if z is None:
            return 0.0 - lin, s
        if self._mu * s <= self._mus_switch:  # _quad_rows(s) (s is finite here)
            ky = sum(map(mul, self._u1_KV, z))
            g, c = self._quad_g1, None
            a_ln = self._mu * s + self._ln_coef  # ln δ_eff
            for lim, gb, cb in self._quad_bands1:
                if a_ln <= lim:
                    g, c = gb, cb
                    break
            # R = right·V: the rotation coordinates of y = V z (rows of the quadrature's modes);
            # Σ_j g_j d_j of ClosedLoopQuadrature.inputs1_unit, its loop called directly
            r = self._quad1._node_terms1(self.tau, s, [sum(map(mul, Rj, z))
                                                       for Rj in self._u1_Rm], ky, g, c)
            if r is not None:
                return math.exp(self._e1 * s) * (ky + r), s
            y = np.array(z) if self.design.dil._V_identity else self.design.dil.V @ np.array(z)
            return float(self._block_quad1(s, y)[-1]), s
        fl = self.flow
        sh, alive = fl.shat1(self.tau, s)
        if not alive:
            return 0.0 - lin, s
        sigma = s - fl.rho * sh
        if abs(sigma) * lam_max >= _C.DILATION_EXP_MAX:
            return float(self.wn @ fl.advance1(self.tau, np.array(xl))) - lin, s
        q = 0.0
        if abs(sh) <= fl.taylor_limit:  # Flow.taylor in z: Σ_j ŝ^j Ã_z^j z / j!
            acc, term = list(z), z
            for j in range(1, TAYLOR_TERMS + 1):
                f = sh / j
                term = [sum(map(operator.mul, Ai, term)) * f for Ai in self._u1_Az]
                acc = [ac + t for ac, t in zip(acc, term, strict=True)]
            for ai, li, wi in zip(a, lam, acc, strict=True):
                q += ai * math.exp(li * sigma) * wi
            return q - lin, s
        # e^{Ãŝ}y = y + left diag(e^{kŝ} − 1) right y (Flow.rotate): in z, Mc·R = I
        w = [expm1_complex(kj * sh) * sum(map(operator.mul, Rj, z))
             for kj, Rj in zip(k, R, strict=True)]
        for ai, li, Mi, zi in zip(a, lam, Mc, z, strict=True):
            q += ai * math.exp(li * sigma) * (zi + sum(map(operator.mul, Mi, w)).real)
        return q - lin, s

    def full_block1(self, x):
        """Single-state fast path of :meth:`full_block`.

        Parameters
        ----------
        x : array_like
            One state (n,).

        Returns
        -------
        ndarray
            (n,) the block [u_{k+n−1}, …, u_k].
        """
        x = np.asarray(x, dtype=float)
        if self.quad_G is not None:
            s, y = self.design.dil.lognorm1(x)
            if self._quad_rows(s):
                return self._block_quad1(s, y)
        return self.Wh_inv @ (self.flow.advance1(self.tau, x) - self.Ahn @ x)

    def full_block(self, x):
        """Stacked [u_{k+n−1}; …; u_k] = W_h⁻¹(Q_{nh}(‖x‖_d) − A_h^n) x (equation (21)),
        the quadrature form by the same rule as :meth:`consistent_u`.

        Parameters
        ----------
        x : array_like
            One state (n,) or a batch (N, n).

        Returns
        -------
        ndarray
            The shape of ``x``.
        """
        return self._blocks(x, last_only=False)[0]

    def consistent_gain(self, r):
        """K̃_h(r) = e_nᵀW_h⁻¹(Q_{nh}(r) − A_h^n), the gain of ũ_h(x) = K̃_h(‖x‖_d)x.

        Parameters
        ----------
        r : float or array_like
            Homogeneous norm value(s) ‖x‖_d.

        Returns
        -------
        ndarray
            (n,) for a scalar r, (N, n) for an array.
        """
        Q = self.flow.Q(self.tau, r)
        return np.einsum("j,...jk->...k", self.wn, Q) - self.wnAhn

    def M(self, r):
        """M_h(r) = F_h + L_h Q_{nh}(r) (closed loop x_{k+1} = M_h(‖x_k‖_d) x_k).

        Parameters
        ----------
        r : float or array_like
            Homogeneous norm value(s).

        Returns
        -------
        ndarray
            (n, n), or (N, n, n) for an array r.
        """
        Q = self.flow.Q(self.tau, r)
        return self.Fh + np.einsum("ij,...jk->...ik", self.Lh, Q)

    def z(self, x):
        """One step of the consistent closed loop, equation (26): z_h(x) = M_h(‖x‖_d) x.

        Parameters
        ----------
        x : array_like
            One state (n,) or a batch (N, n).

        Returns
        -------
        ndarray
            The shape of ``x``.
        """
        x = np.asarray(x, dtype=float)
        X = np.atleast_2d(x)
        out = X @ self.Fh.T + (self.Qx(X) @ self.wn)[:, None] * self.Bh[:, 0]
        return out[0] if x.ndim == 1 else out


# ---------------------------------------------------------------------- schemes
class SingleInputScheme(SchemeProtocol):
    """Base of the single-input schemes; implements :class:`homdisc_cli.schemes.protocol.Scheme`.

    A sampled-time controller: ``control(x)`` gives u_k for the measured x_k.

    ``batch(X)`` evaluates a stateless scheme on (N, n) states -> (N, m).
    ``exact_flow`` marks the sampling-free reference (the simulator then propagates
    with Q_h instead of the zero-order hold).

    Parameters
    ----------
    design : Design
        The homogeneous design.
    h : float
        Sampling period.
    sampler : Sampler, optional
        Shared precomputation for (design, h).
    """

    name = "scheme"
    stateful = False
    exact_flow = False

    def __init__(self, design, h: float, sampler: Sampler | None = None):
        self.design, self.h = design, float(h)
        self.sampler = sampler

    def reset(self):
        """Forget any internal state (start of a new trajectory)."""

    def batch(self, X):
        """The inputs for a batch of states (stateless schemes).

        Parameters
        ----------
        X : array_like
            (N, n) measured states.

        Returns
        -------
        ndarray
            (N, m) inputs.
        """
        raise NotImplementedError

    def batch_stepper(self):
        return self.batch

    def control(self, x):
        """The input u_k for the measured state x_k.

        Parameters
        ----------
        x : array_like
            (n,) measured state x_k.

        Returns
        -------
        ndarray
            (m,) the input u_k.
        """
        return self.batch(np.asarray(x, dtype=float)[None])[0]


class ExplicitScheme(SingleInputScheme):
    """u_k = u(x_k), equation (41)."""

    name = "explicit"

    def batch(self, X):
        return continuous_control(self.design, np.atleast_2d(X))

    def control(self, x):
        return continuous_control1(self.design, x)


class ContinuousScheme(ExplicitScheme):
    """Sampling-free closed loop (reference): u(t) = u(x(t)), propagated exactly by Q_τ.

    ``advance(tau, x)`` is the exact closed-loop flow x(t+τ) = Q_τ(‖x‖_d)x (Corollary 1);
    ``continuous(x)`` is u(x), for simulators that must integrate the loop themselves
    (e.g. under an additive perturbation).

    Parameters
    ----------
    design : Design
        The homogeneous design.
    h : float
        Sampling period.
    sampler : Sampler, optional
        Shared precomputation for (design, h).
    """

    name = "continuous"
    exact_flow = True
    vector_advance = True

    def __init__(self, design, h, sampler=None):
        super().__init__(design, h, sampler)
        self.flow = sampler.flow if sampler is not None else Flow(design)

    def advance(self, tau, x):
        """The exact sampling-free closed loop over τ (Corollary 1).

        Parameters
        ----------
        tau : float
            Time step.
        x : array_like
            (n,) or (N, n).

        Returns
        -------
        ndarray
            x(t+τ) of the sampling-free loop.
        """
        if np.ndim(x) == 1 and np.ndim(tau) == 0:
            return self.flow.advance1(tau, x)
        return self.flow.advance(tau, x)

    def continuous(self, x):
        """u(x) of the sampling-free loop (for simulators that integrate it).

        Parameters
        ----------
        x : array_like
            (n,) state.

        Returns
        -------
        ndarray
            (m,) u(x).
        """
        return continuous_control1(self.design, x)


class ConsistentScheme(SingleInputScheme):
    """u_k = ũ_h(x_k) = K̃_h(‖x_k‖_d) x_k, equation (22)."""

    name = "consistent"

    def batch(self, X):
        return self.sampler.consistent_u(np.atleast_2d(X))[:, None]

    def batch_stepper(self):
        """A fresh per-sample input function for N trajectories advanced together: the
        batched :meth:`control1`, each state's norm iteration started from its previous
        ln‖x‖_d advanced by the sampling-free loop over h (a start only, see
        :meth:`Sampler.consistent_u_s`).

        Returns
        -------
        callable
            ``step(X)``: (N, n) measured states at this sample -> (N, 1) inputs.
        """
        S, h = self.sampler, self.h
        mu = float(self.design.mu)
        lnh = math.log(abs(mu) * self.design.rho * h)
        state = {"s": None}

        def step(X):
            X = np.atleast_2d(np.asarray(X, dtype=float))
            s0 = state["s"]
            if s0 is not None and s0.shape[0] != X.shape[0]:
                s0 = None
            u, s = S.consistent_u_s(X, s0)
            with np.errstate(all="ignore"):
                # s − ρŝ(h, s) = s − ln(1 + μρh e^{μs})/μ (NaN where the flow stops: μ < 0
                # and μρh e^{μs} ≤ −1; the next start is then the usual one)
                a = mu * s
                a += lnh
                if mu > 0:
                    state["s"] = s - np.logaddexp(0.0, a) / mu
                else:
                    np.expm1(a, out=a)
                    np.negative(a, out=a)
                    np.log(a, out=a)
                    a /= mu
                    state["s"] = s - a
            return u[:, None]

        return step

    def control(self, x):
        return np.array([self.sampler.consistent_u1_s(x)[0]])

    _s_next = None  # control1's start of the norm's Newton iteration

    def reset(self):
        self._s_next = None

    def control1(self, x) -> float:
        """u_k as a float, for x_k a list of floats (the simulator's plain-float loop).

        The norm's Newton iteration starts from the previous call's ln‖x‖_d advanced by the
        sampling-free loop over h (ln‖x(t+h)‖_d = s − ρŝ(h, s), Corollary 1): a start
        only, the value is that of a cold start to rounding; :meth:`reset` forgets it.

        Parameters
        ----------
        x : list of float
            (n,) measured state x_k.

        Returns
        -------
        float
        """
        S = self.sampler
        u, s = S.consistent_u1_s(x, self._s_next)
        sh, alive = S.flow.shat1(self.h, s)  # (not alive for s = ±inf or NaN)
        self._s_next = s - S.flow.rho * sh if alive else None
        return u


class FullScheme(SingleInputScheme):
    """Equation (21): every n samples, the n inputs computed from x_k.

    Parameters
    ----------
    design : Design
        The homogeneous design.
    h : float
        Sampling period.
    sampler : Sampler, optional
        Shared precomputation for (design, h).
    """

    name = "full"
    stateful = True

    def __init__(self, design, h, sampler=None):
        super().__init__(design, h, sampler)
        self._queue: list[np.ndarray] = []

    def reset(self):
        self._queue = []

    def batch(self, X):
        """The inputs for a batch of states (stateless schemes).

        Parameters
        ----------
        X : array_like
            (N, n) measured states.

        Returns
        -------
        ndarray
            (N, m) inputs.

        Raises
        ------
        DesignError
            Always: the scheme is stateful.
        """
        raise DesignError("the full scheme is stateful; call control() sample by sample")

    def batch_stepper(self):
        """A fresh per-sample input function for N trajectories advanced together: every n
        samples the n inputs of each trajectory are computed from its measured state.

        Returns
        -------
        callable
            ``step(X)``: (N, n) measured states at this sample -> (N, 1) inputs.
        """
        n = self.design.n
        state = {"block": None, "j": n}

        def step(X):
            if state["j"] >= n:
                # rows: [u_{k+n-1}, ..., u_k] per trajectory; applied in time order
                state["block"] = self.sampler.full_block(np.atleast_2d(X))[:, ::-1]
                state["j"] = 0
            u = state["block"][:, state["j"]]
            state["j"] += 1
            return u[:, None]

        return step

    def control(self, x):
        if not self._queue:
            block = self.sampler.full_block1(x)
            # block = [u_{k+n-1}, ..., u_k]: apply in time order
            self._queue = [np.array([b]) for b in block[::-1]]
        return self._queue.pop(0)


class SemiImplicitScheme(SingleInputScheme):
    """HCS Toolbox ``si_hpc``: u_k = K_x (I − h(A + B K_x))⁻¹ x_k with K_x the homogeneous gain."""

    name = "semi_implicit"

    def control(self, x):
        d = self.design
        x = np.asarray(x, dtype=float)
        Kx = gain_matrix(d, x)
        with np.errstate(all="ignore"):
            Msys = np.eye(d.n) - self.h * (d.A + d.B @ Kx)
            return Kx @ np.linalg.solve(Msys, x)

    def batch(self, X):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        d = self.design
        Kx = gain_matrix(d, X)  # (N, m, n)
        Acl = d.A[None] + np.einsum("ij,kjl->kil", d.B, Kx)
        Msys = np.eye(d.n)[None] - self.h * Acl
        with np.errstate(all="ignore"):
            z = np.linalg.solve(Msys, X[:, :, None])[:, :, 0]
            return np.einsum("kij,kj->ki", Kx, z)


_CLASSES = {
    "explicit": ExplicitScheme,
    "full": FullScheme,
    "consistent": ConsistentScheme,
    "semi_implicit": SemiImplicitScheme,
    "continuous": ContinuousScheme,
}


def make_scheme(name: str, design, h: float, sampler: Sampler | None = None) -> SingleInputScheme:
    """Build the sampled-time scheme ``name`` for (design, h).

    Parameters
    ----------
    name : str
        One of :data:`SCHEMES` (``explicit``, ``full``, ``consistent``,
        ``semi_implicit``, ``continuous``).
    design : Design
        The homogeneous design.
    h : float
        Sampling period.
    sampler : Sampler, optional
        Shared precomputation for (design, h) (built when a scheme needs one).

    Returns
    -------
    Scheme

    Raises
    ------
    DesignError
        For an unknown name, or the continuous reference with μ = 0.
    """
    check_name(name, SCHEMES, "scheme", error=DesignError)
    needs_sampler = name in SAMPLER_SCHEMES
    if needs_sampler and sampler is None:
        sampler = Sampler(design, h)
    if name == "continuous" and design.mu == 0:
        raise DesignError("the continuous reference needs mu != 0")
    return _CLASSES[name](design, h, sampler)
