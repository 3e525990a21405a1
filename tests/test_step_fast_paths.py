"""The per-sample fast paths of a single trajectory against their slow counterparts.

- the simulator's plain-float ZOH loop (single input, n ≤ 8, a scheme with ``control1``)
  against the numpy loop (the same scheme without ``control1``), with noise, dense points
  and every way a run can stop;
- the warm start of the norm's Newton iteration (``Dilation.lognorm1_z(x, s0)``): any
  start gives the cold-start value to rounding, at 1e-300..1e300 and exact zero;
- the fewer-node quadrature rules of the single-state consistent control at small δ_eff
  (``ClosedLoopQuadrature.bands``) against the full rule, within the rounding and
  truncation bounds of the two (the high-precision comparison of both paths is
  tests/test_control_accuracy.py);
- the sample grid without per-sample formatting against the 12-digit string rounding.
"""

from __future__ import annotations

import math
import operator

import numpy as np
import pytest
from conftest import FAST_PATH_CONFIGS, design_and_sampler

from homdisc_cli.errors import DesignError
from homdisc_cli.schemes.sampling import Sampler, make_scheme
from homdisc_cli.simulation.noise import Signal
from homdisc_cli.simulation.simulate import sample_times, simulate

EPS = float(np.finfo(float).eps)
NAMES = FAST_PATH_CONFIGS
_setup = design_and_sampler


class NoFloatPath:
    """The same scheme without ``control1``: the simulator takes its numpy loop."""

    def __init__(self, inner):
        self.inner = inner
        self.name, self.h, self.exact_flow = inner.name, inner.h, inner.exact_flow
        self.stateful = inner.stateful

    def reset(self):
        self.inner.reset()

    def control(self, x):
        return self.inner.control(x)


class Fixed:
    """u_k from a list (then repeated), with and without ``control1``."""

    name, h, exact_flow, stateful = "fixed", 0.1, False, True

    def __init__(self, values):
        self.values = list(values)

    def reset(self):
        self.k = 0

    def control1(self, x):
        v = self.values[min(self.k, len(self.values) - 1)]
        self.k += 1
        return v

    def control(self, x):
        return np.array([self.control1(list(x))])


def _both(A, B, h, scheme_fast, scheme_slow, x0, T, **kw):
    a = simulate(A, B, h, scheme_fast, x0, T, **kw)
    b = simulate(A, B, h, scheme_slow, x0, T, **kw)
    return a, b


@pytest.mark.parametrize("name", NAMES[:4])
@pytest.mark.parametrize("noise", ["none", "measurement", "perturbation"])
def test_float_loop_matches_numpy_loop(name, noise):
    sp, d, S = _setup(name)
    kw = {"intersample": 2}
    if noise == "measurement":
        kw["measurement"] = Signal("uniform", amplitude=1e-3, seed=3, role=1)
    elif noise == "perturbation":
        kw["perturbation"] = Signal("uniform", amplitude=1e-2, seed=5)
    T = min(sp.simulation.t_final, 400 * sp.h)
    fast = make_scheme("consistent", d, sp.h, S)
    slow = NoFloatPath(make_scheme("consistent", d, sp.h, S))
    a, b = _both(d.A, d.B, sp.h, fast, slow, sp.x0_array(), T, **kw)
    assert a.x.shape == b.x.shape and a.u.shape == b.u.shape
    assert np.array_equal(a.t, b.t)
    # the two loops differ only in the rounding of A_h x (summation order) and in the
    # norm's start (warm in control1): relative to the run's scale, a few hundred eps
    # after the contraction of the closed loop
    scale = float(np.max(np.abs(b.x)))
    assert np.max(np.abs(a.x - b.x)) <= 1e-12 * scale
    assert np.max(np.abs(a.xm - b.xm)) <= 1e-12 * scale
    assert np.max(np.abs(a.x_dense - b.x_dense)) <= 1e-12 * scale
    uscale = max(float(np.max(np.abs(b.u))), 1e-300)
    assert np.max(np.abs(a.u - b.u)) <= 1e-10 * uscale
    for key in ("settling_time", "diverged", "diverged_at", "diverged_reason", "steps"):
        assert a.metrics[key] == b.metrics[key], key


@pytest.mark.parametrize("values, bound, reason", [
    ([1.0, 2.0, 1e20], 1e12, "divergence bound"),
    ([1.0, math.nan], 1e12, "control not finite"),
    ([1.0, math.inf], 1e12, "control not finite"),
    ([1.0, 1e308], math.inf, "state not finite"),  # squares overflow long before the state
])
def test_float_loop_stops_like_numpy_loop(values, bound, reason):
    A = np.eye(3, k=1)
    B = np.array([[0.0], [0.0], [1.0]])
    a, b = _both(A, B, 0.1, Fixed(values), NoFloatPath(Fixed(values)), [1.0, 0.0, 0.0], 5.0,
                 intersample=1, divergence_bound=bound)
    assert a.metrics["diverged"] and reason in a.metrics["diverged_reason"]
    for key in ("diverged_at", "diverged_reason", "steps"):
        assert a.metrics[key] == b.metrics[key], key
    assert a.x.shape == b.x.shape and a.u.shape == b.u.shape
    assert a.x_dense.shape == b.x_dense.shape
    # (the two loops sum A_h x in different orders: rounding)
    assert np.allclose(a.x, b.x, rtol=1e-14, atol=0) and np.array_equal(a.u, b.u, equal_nan=True)


def test_float_loop_is_used_only_where_it_applies():
    sp, d, S = _setup("tune_chain6")  # n = 6: float loop; agreement as above
    fast = make_scheme("consistent", d, sp.h, S)
    a, b = _both(d.A, d.B, sp.h, fast, NoFloatPath(make_scheme("consistent", d, sp.h, S)),
                 sp.x0_array(), 100 * sp.h)
    assert np.max(np.abs(a.x - b.x)) <= 1e-12 * float(np.max(np.abs(b.x)))


@pytest.mark.parametrize("name", NAMES)
def test_warm_started_norm_equals_cold(name):
    sp, d, S = _setup(name)
    dil = d.dil
    rng = np.random.default_rng(11)
    X = rng.standard_normal((60, d.n)) * 10.0 ** rng.uniform(-300, 300, size=(60, 1))
    X = np.vstack([X, rng.standard_normal((40, d.n)), np.eye(d.n) * 1e-300,
                   np.eye(d.n) * 1e300])
    lam = float(np.max(np.abs(dil.lam)))
    # both ends are roots of ln f evaluated with rounding n·eps·cond(H) (f = zᵀHz in the
    # eigenbasis), and the slope of ln f is at least 2β in size: that, plus the step rule
    ev = d.n * EPS * dil.cond_norm / (2.0 * dil.beta)
    for x in X:
        s, z = dil.lognorm1_z(x)
        if not math.isfinite(s) or abs(s) * lam > 600:  # d(−s) beyond the double range
            continue
        for s0 in (s, s + 1e-6, s - 0.3, s * 1.5 + 2.0, -s, 1e300, -math.inf, math.nan):
            s1, z1 = dil.lognorm1_z(x.tolist(), s0)
            assert abs(s1 - s) <= 8 * EPS * (1.0 + abs(s)) + ev, (list(x), s0, s1, s)
            zs = max(map(abs, z))
            assert max(abs(p - q) for p, q in zip(z, z1, strict=True)) <= 1e-12 * zs
    assert dil.lognorm1_z([0.0] * d.n, 1.0) == (-math.inf, None)


def test_nan_anywhere_in_a_state_is_refused():
    sp, d, S = _setup("paper_si_ft")
    for x in ([1.0, math.nan, 0.0], [0.0, 0.0, math.nan], [math.nan, 1.0, 0.0]):
        with pytest.raises(DesignError, match="NaN or inf"):
            d.dil.lognorm1_z(np.array(x))
        with pytest.raises(DesignError, match="NaN or inf"):
            d.dil.lognorm1_z(x)


@pytest.mark.parametrize("name", NAMES)
def test_control1_matches_control_along_a_run(name):
    """control1 (warm norm start, list input) against control (cold) on the states of a run."""
    sp, d, S = _setup(name)
    sch = make_scheme("consistent", d, sp.h, S)
    r = simulate(d.A, d.B, sp.h, sch, sp.x0_array(), min(sp.simulation.t_final, 200 * sp.h))
    sch.reset()
    u1 = np.array([sch.control1(x.tolist()) for x in r.xm])
    u0 = np.array([sch.control(x)[0] for x in r.xm])
    scale = np.abs(S.Qx(r.xm)) @ np.abs(S.wn) + np.abs(r.xm) @ np.abs(S.wnAhn)
    scale[scale == 0] = 1.0
    assert np.max(np.abs(u1 - u0) / scale) < 1e-12


def _unit_scale(S, x):
    """e^{(1+μ)s}(|Ky| + Σ_j |g_j||d_j|)-type scale of the quadrature form: |u_0| plus the
    largest |u_j − u_0| bound, from the full rule's node values."""
    d = S.design
    s, y = d.dil.lognorm1(x)
    q = S.flow.quad
    U = q.inputs(S.tau, np.array([s]), y[None])[:, 0]
    return float(np.sum(np.abs(S.quad_G[:, -1]) * np.abs(U)) + abs(U[0]))


@pytest.mark.parametrize("name", NAMES)
def test_fewer_node_rules_agree_with_the_full_rule(name):
    sp, d, S = _setup(name)
    q = S.flow.quad
    assert q is not None
    assert [c.size for _, c, _ in q.bands] == sorted(c.size for _, c, _ in q.bands)
    assert all(c.size < q.nodes.size for _, c, _ in q.bands)
    assert all(lim <= math.log(q.delta_switch) + 1e-12 for lim, _, _ in q.bands)
    assert len(q.bands) > 0  # every shipped design has at least one cheaper rule
    coef = abs(d.mu) * d.rho * S.tau
    rng = np.random.default_rng(5)
    _, Y = d.dil.lognorm(rng.normal(size=(4, d.n)), return_projection=True)
    R = S._u1[2]
    mul = operator.mul
    checked = 0
    for lim, _, _ in q.bands:
        for deff in (math.exp(lim), 1e-3 * math.exp(lim), 1e-9):
            s = math.log(deff / coef) / d.mu
            for x in d.dil.apply(np.full(len(Y), s), Y):
                if not (np.all(np.isfinite(x)) and np.max(np.abs(x)) < 1e290):
                    continue
                u_band = S.consistent_u1(x)
                sx, z = d.dil.lognorm1_z(x)
                ky = sum(map(mul, S._u1_KV, z))
                ry = [sum(map(mul, R[j], z)) for j in q.mode_index]
                u_full = q.inputs1_unit(S.tau, sx, ry, ky, S._quad_g1)
                assert u_full is not None
                tol = 4.0 * q.error_bound + 64 * (d.n + q.nodes.size) * EPS
                assert abs(u_band - u_full) <= tol * _unit_scale(S, x), (deff, u_band, u_full)
                checked += 1
    assert checked > 0


@pytest.mark.parametrize("h", [0.05, 0.2, 0.1, 1e-3, 0.3, 1 / 3, 0.0123456789, 2.5e-7, 0.7,
                               1.0, 3.0, 12.5, 0.015625, 0.123456789012, 7e-13])
@pytest.mark.parametrize("K", [1, 7, 160, 10000, 123457])
def test_sample_times_equal_the_12_digit_rounding(h, K):
    t = np.arange(K + 1) * h
    ref = np.array([float(f"{v:.12g}") for v in t])
    assert np.array_equal(sample_times(K, h), ref)


# ------------------------------------------------------------ certificate kernel step
def _kernel_vs_sampler(d, deltas, seed):
    from homdisc_cli.certificate.kernel import _Kernel
    from homdisc_cli.core.flow import Flow

    hhat = d.hhat
    fl = Flow(d)
    ker = _Kernel(d, fl, Sampler(d, hhat, flow=fl), np.asarray(deltas, dtype=float))
    rng = np.random.default_rng(seed)
    N = 40
    # ‖y‖_d from 1e-3 to 1e3: at each δ row some states take the quadrature form and
    # some the direct formula (the kernel gathers the former)
    _, Y0 = d.dil.lognorm(rng.normal(size=(N, d.n)), return_projection=True)
    Y = d.dil.apply(rng.uniform(-3, 3, N) * math.log(10.0), Y0)
    D = len(deltas)
    C = [np.tile((Y @ ker.Vinv.T)[:, i], (D, 1)) for i in range(d.n)]
    live = np.ones((D, N), bool)
    s, Z, zero, bad = ker.lognorm(C, np.full((D, N), np.nan), live)
    out = ker.advance(C, s, Z, live & ~zero & ~bad)
    got = np.stack([np.real(c) for c in out], axis=-1) @ ker.V.T  # (D, N, n)
    a = d.mu * s + ker.lndelta
    # the kernel takes the direct formula only above the switch, where its cancellation
    # factor is at most κ(δ_switch) (homogeneity); the quadrature within its error bound
    kap = float(fl.kappa(np.array([fl.quad.delta_switch]))[0])
    tol = 256 * d.n * EPS * kap + 8 * fl.quad.error_bound
    mixed = 0
    for r, dl in enumerate(deltas):
        # reference: y_{k+1} = A_h y + B_h ũ_h(y), ũ_h by the sampler's own switching (no
        # cancellation in the sum; Sampler.z would cancel by κ(δ))
        S = Sampler(d, dl * hhat, flow=fl)
        ref = Y @ S.Ah.T + np.outer(S.consistent_u(Y), S.Bh[:, 0])
        scale = np.max(np.abs(Y), axis=1) + np.max(np.abs(ref), axis=1)
        err = np.max(np.abs(got[r] - ref), axis=1) / scale
        assert np.all(err <= tol), (dl, float(err.max()), tol)
        q = a[r] <= math.log(ker.delta_switch)
        mixed += bool(q.any() and (~q).any())
    return mixed


@pytest.mark.parametrize("which", ["sdp", "block"])
def test_kernel_step_of_complex_mode_designs_matches_the_sampler(which):
    """tune_chain6: Ã is X-skew only to ~1e-11..1e-9, so the kernel takes its complex-mode
    branch (conjugate pairs in real arithmetic) and gathers the quadrature states."""
    from homdisc_cli.core.flow import Flow
    from homdisc_cli.tune.search import family_design

    sp, d, S = _setup("tune_chain6")
    if which == "block":
        d = family_design(d.A, d.B, d.mu, d.rho, np.ones(d.n - 1))
    assert not Flow(d).exact_rotation
    mixed = _kernel_vs_sampler(d, [1e-3, 0.02, 0.1, 0.5, 1.0], seed=8)
    assert mixed >= 2  # rows where both forms occur (the gather is exercised)


def test_kernel_step_of_rotation_design_matches_the_sampler():
    sp, d, S = _setup("paper_si_ft")
    _kernel_vs_sampler(d, [1e-3, 0.05, 0.5], seed=9)
