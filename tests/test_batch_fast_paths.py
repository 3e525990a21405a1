"""The batched fast paths of the Monte Carlo step against their slow or independent
counterparts.

- ``ClosedLoopQuadrature.integrate_unit`` (nodes × states in real arithmetic, scratch
  arrays, chunks, the tan form of e^{ibŝ} − 1) against the plain-float single-state loop
  ``inputs1_unit`` (an independent implementation of the same rule), against its own sin/cos
  branch and across chunk boundaries;
- ``Dilation.lognorm(below=...)``: only states whose bracket lies below the level are
  skipped, and there the flow has stopped (ũ_h is then −e_nᵀW_h⁻¹A_hⁿx without the norm);
- ``ConsistentScheme.batch_stepper`` (the norm iteration warm-started from the previous
  sample) against the cold batch ``consistent_u`` and the single-state ``consistent_u1``,
  with states from 1e-300 to 1e300 and exact zeros in the batch;
- Monte Carlo runs started at the extremes against the single-trajectory simulator.

Tolerances: the quadrature comparisons are within the rounding of the two sums,
c·(n + q)·eps·(|u_0| + Σ_j|g_j||u_j|) (the scale of ``_unit_scale``); the control comparisons
within 1e-12 of |e_nᵀW_h⁻¹Q_{nh}x| + |e_nᵀW_h⁻¹A_hⁿx| (the two terms that cancel in ũ_h),
as tests/test_fast_paths.py: the same maps evaluated in another order differ by a few eps
times the norm's condition number and the cancellation factor (≤ 1e3 for these designs).
"""

from __future__ import annotations

import math
import operator

import numpy as np
import pytest
from conftest import FAST_PATH_CONFIGS, design_and_sampler

import homdisc_cli.core.flow as flow_mod
from homdisc_cli.schemes.sampling import make_scheme
from homdisc_cli.simulation.montecarlo import simulate_runs
from homdisc_cli.simulation.simulate import simulate

EPS = float(np.finfo(float).eps)
NAMES = FAST_PATH_CONFIGS
_setup = design_and_sampler


def _quad_states(d, S, N_per=12, seed=3):
    """(s, y) of states in the quadrature form: δ_eff from the switch down to 1e-12."""
    q = S.flow.quad
    coef = abs(d.mu) * d.rho * S.tau
    rng = np.random.default_rng(seed)
    _, Y0 = d.dil.lognorm(rng.normal(size=(N_per, d.n)), return_projection=True)
    ss, ys = [], []
    for deff in (q.delta_switch, 0.5 * q.delta_switch, 1e-2 * q.delta_switch, 1e-6, 1e-12):
        s = math.log(deff / coef) / d.mu
        ss.append(np.full(N_per, s))
        ys.append(Y0)
    return np.concatenate(ss), np.vstack(ys)


def _scale(S, s, y):
    """|u_0| + Σ_j |g_j||u_j| per state (the size of the terms the quadrature sums)."""
    q = S.flow.quad
    U = q.inputs(S.tau, s, y)  # (q, N)
    return np.abs(S.quad_G[:, -1]) @ np.abs(U) + np.abs(U[0])


@pytest.mark.parametrize("name", NAMES)
def test_batched_quadrature_matches_the_single_state_loop(name, monkeypatch):
    sp, d, S = _setup(name)
    q = S.flow.quad
    s, y = _quad_states(d, S)
    got = q.integrate_unit(S.tau, s, y, S._quad_g_last)
    R = S._u1[2]
    mul = operator.mul
    ref = []
    for si, yi in zip(s, y, strict=True):
        z = d.dil.Vinv @ yi
        ky = float(np.dot(S._u1_KV, z))
        ry = [sum(map(mul, R[j], z.tolist())) for j in q.mode_index]
        ref.append(q.inputs1_unit(S.tau, float(si), ry, ky, S._quad_g1))
    ref = np.array(ref, dtype=float)
    tol = 64 * (d.n + q.nodes.size) * EPS * _scale(S, s, y)
    assert np.all(np.abs(got - ref) <= tol), float(np.max(np.abs(got - ref) / tol))
    # the sin/cos branch of e^{ibŝ} − 1 (taken beyond QUAD_TAN_MAX) gives the same
    monkeypatch.setattr(flow_mod, "QUAD_TAN_MAX", -1.0)
    sc = q.integrate_unit(S.tau, s, y, S._quad_g_last)
    assert np.all(np.abs(sc - ref) <= tol)
    # the full weight matrix in several chunks: its last column is the same sum
    monkeypatch.setattr(flow_mod, "QUAD_CHUNK", 7)
    blk = q.integrate_unit(S.tau, s, y, S.quad_G)
    assert blk.shape == (s.size, d.n)
    assert np.all(np.abs(blk[:, -1] - ref) <= tol)


def test_quadrature_tan_form_is_accurate_to_the_pole_margin():
    """e^{ix} − 1 from t = tan(x/4) against the sin/cos form (−2sin²(x/2), 2sin(x/2)cos(x/2),
    each within an ulp or two): within 4 ulps of |e^{ix} − 1| = 2|sin(x/2)| for every x up to
    |x/4| = QUAD_TAN_MAX, from 1e-300 (no loss of relative accuracy at small angles)."""
    x = np.concatenate([np.geomspace(1e-300, 4 * flow_mod.QUAD_TAN_MAX, 4000)])
    x = np.concatenate([x, -x])
    t = np.tan(x / 4)
    t2 = t * t
    den = (1 + t2) ** 2
    er, ei = -8 * t2 / den, 4 * t * (1 - t2) / den
    sn = np.sin(x / 2)
    rr, ri = -2 * sn * sn, 2 * sn * np.cos(x / 2)  # 1 ulp forms
    mag = 2 * np.abs(sn)
    assert np.all(np.hypot(er - rr, ei - ri) <= 4 * EPS * mag)


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_remark_n2", "tune_chain6"])
def test_norm_below_skips_only_states_where_the_flow_stopped(name):
    sp, d, S = _setup(name)
    assert d.mu < 0 and S._s_stopped is not None
    rng = np.random.default_rng(7)
    X = rng.standard_normal((300, d.n)) * 10.0 ** rng.uniform(-300, 300, size=(300, 1))
    X = np.vstack([X, np.zeros((2, d.n)), np.eye(d.n) * 1e-300, np.eye(d.n) * 1e300])
    s_ref, y_ref = d.dil.lognorm(X, return_projection=True)
    s_b, y_b = d.dil.lognorm(X, return_projection=True, below=S._s_stopped)
    skipped = np.isnan(s_b)
    assert skipped.any() and (~skipped).any()
    # skipped: the norm is below the level, so δ_eff ≥ 1 on the window and Q_{nh} = 0
    assert np.all(s_ref[skipped] < S._s_stopped)
    _, alive = S.flow.shat(S.tau, s_ref[skipped])
    assert not alive.any()
    assert np.all(y_b[skipped] == 0.0)
    keep = ~skipped
    fin = keep & np.isfinite(s_ref)
    assert np.array_equal(np.isfinite(s_b[keep]), np.isfinite(s_ref[keep]))
    np.testing.assert_allclose(s_b[fin], s_ref[fin], rtol=4 * EPS, atol=4 * EPS)
    np.testing.assert_allclose(y_b[keep], y_ref[keep], rtol=1e-14, atol=1e-14)
    # and the control of the skipped states is the stopped flow's −e_nᵀW_h⁻¹A_hⁿx
    u = S.consistent_u(X)
    np.testing.assert_array_equal(u[skipped], -(X[skipped] @ S.wnAhn))


def _cold_u(S, X):
    """ũ_h of a batch with every norm iteration from its usual start and no skipping."""
    keep = S._s_stopped
    try:
        S._s_stopped = None
        return S.consistent_u(X)
    finally:
        S._s_stopped = keep


@pytest.mark.parametrize("name", NAMES)
def test_batch_stepper_matches_cold_and_single_state_controls(name):
    sp, d, S = _setup(name)
    sch = make_scheme("consistent", d, sp.h, S)
    rng = np.random.default_rng(2)
    X = rng.standard_normal((40, d.n)) * 10.0 ** rng.uniform(-2, 2, size=(40, 1))
    X[0] = 0.0
    X[1] *= 1e-300 / np.max(np.abs(X[1]))
    X[2] *= 1e300 / np.max(np.abs(X[2]))
    step = sch.batch_stepper()
    checked = 0
    for _ in range(60):
        U = step(X)[:, 0]
        cold = _cold_u(S, X)
        scale = np.abs(S.Qx(X)) @ np.abs(S.wn) + np.abs(X) @ np.abs(S.wnAhn)
        scale[scale == 0] = 1.0
        assert np.all(np.isfinite(U))
        assert np.max(np.abs(U - cold) / scale) < 1e-12
        for i in (0, 1, 2, 7):
            assert abs(U[i] - S.consistent_u1(X[i])) <= 1e-12 * scale[i]
        checked += 1
        with np.errstate(over="ignore", invalid="ignore"):
            Xn = X @ S.Ah.T + np.outer(U, S.Bh[:, 0])
        ok = np.isfinite(Xn).all(axis=1) & (np.abs(Xn).max(axis=1) < 1e300)
        X = np.where(ok[:, None], Xn, X)
    assert checked == 60
    # a batch of another size starts afresh (no stale warm start)
    assert step(X[:5]).shape == (5, 1)


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt", "tune_chain6"])
def test_monte_carlo_runs_from_the_extremes_match_single_runs(name):
    sp, d, S = _setup(name)
    sch = make_scheme("consistent", d, sp.h, S)
    x0 = sp.x0_array()
    X0 = np.vstack([x0, np.zeros(d.n), x0 * 1e-300, x0 * 1e-150, x0 * 1e100,
                    -x0 * 3.0, np.eye(d.n)[-1] * 1e-3])
    T = min(sp.simulation.t_final, 120 * sp.h)
    R = simulate_runs(d.A, d.B, sp.h, sch, X0, T, P=d.P, divergence_bound=1e200)
    for i in range(len(X0)):
        r = simulate(d.A, d.B, sp.h, sch, X0[i], T, divergence_bound=1e200)
        nr = np.linalg.norm(r.x, axis=1)
        assert bool(R.metrics["diverged"][i]) == r.diverged
        m = len(nr)
        # relative, and absolute at the rounding residue once a finite-time loop is at 0
        tol = 1e-9 * nr + 1e-12 * np.max(nr)
        assert np.all(np.abs(R.norms[:m, i] - nr) <= tol), i
