"""design.method block: the closed-form block construction solves the LMI (12) without a
solver, on chains and on a plant in other coordinates, and covers the whole family."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import CONFIGS

from homdisc_cli.spec.config import load_spec
from homdisc_cli.synthesis.design import METHODS, design_controller
from homdisc_cli.synthesis.design_block import chain_gamma, chain_X


def chain(n):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    return A, B


def _balanced_min_eigs(d):
    """min eig of X and of G_dX + XG_dᵀ after the diagonal scaling by √diag X (the exact
    sign, even when cond X is far beyond 1e16)."""
    s = np.sqrt(np.diag(d.X))
    Xh = d.X / np.outer(s, s)
    G = d.Gd @ d.X + d.X @ d.Gd.T
    Gh = G / np.outer(s, s)
    return np.linalg.eigvalsh(Xh)[0], np.linalg.eigvalsh(0.5 * (Gh + Gh.T))[0]


def test_methods_agree_with_config():
    from homdisc_cli.spec import models

    assert set(models.METHODS) == set(METHODS)


@pytest.mark.parametrize("n", [2, 3, 4, 6, 8, 12])
@pytest.mark.parametrize("mu", [-1.0, -0.5, -0.2, 0.05])
def test_block_chain_lmi(n, mu):
    A, B = chain(n)
    d = design_controller(A, B, mu, 1.5, method="block")
    assert d.source == "block"
    assert d.lmi_residual <= 1e-10
    x_min, g_min = _balanced_min_eigs(d)
    assert x_min > 0 and g_min > 0
    assert d.X[0, 0] == pytest.approx(1.0)


def test_block_rotated_plant_lmi():
    spec = load_spec(CONFIGS / "sdp_nilpotent_rotated.yaml")
    kw = spec.design_kwargs()
    kw["method"] = "block"
    kw["objective"] = None
    d = design_controller(**kw)
    assert d.lmi_residual <= 1e-10
    # the residual recomputed here from the raw matrices, not the design's own report
    R = d.A0 @ d.X + d.X @ d.A0.T + d.B @ d.Y + d.Y.T @ d.B.T + d.rho * (d.Gd @ d.X + d.X @ d.Gd.T)
    assert np.linalg.norm(R) <= 1e-10 * np.linalg.norm(d.X)
    assert np.linalg.eigvalsh(d.X)[0] > 0
    assert np.linalg.eigvalsh(d.Gd @ d.X + d.X @ d.Gd.T)[0] > 0
    assert not np.allclose(d.A, np.diag(np.ones(2), 1))  # really other coordinates


def test_block_via_spec_and_cli(cli, write_spec, tmp_path):
    import json

    from conftest import chain3

    p = write_spec(chain3(design={"method": "block"}))
    r = cli("design", p, "-o", tmp_path / "out")
    assert r.exit_code == 0, r.stderr
    g = json.loads((tmp_path / "out" / "gains.json").read_text())
    assert g["source"] == "block" and g["lmi_residual"] <= 1e-10


@pytest.mark.parametrize("n", [3, 5, 7])
def test_gamma_round_trip_and_threshold_is_the_boundary(n):
    """γ ↦ X ↦ γ is the identity, and a diagonal entry below its threshold breaks
    positive definiteness: the thresholds are exact, so the parameterization covers the
    whole normalized family."""
    rng = np.random.default_rng(n)
    g = np.exp(rng.uniform(-2, 1, n - 1))
    X, Y = chain_X(n, -0.3, 1.0, g)
    np.testing.assert_allclose(chain_gamma(X, -0.3), g, rtol=1e-8)
    A, B = chain(n)
    d = design_controller(A, B, -0.3, 1.0, X=X, Y=Y, polish=False)
    assert d.lmi_residual <= 1e-12
    # push the last diagonal entry just below its threshold: lose definiteness
    thr = X[-1, -1] / (1.0 + g[-1])
    Xb = X.copy()
    Xb[-1, -1] = thr * (1 - 1e-6)
    s = np.sqrt(np.abs(np.diag(Xb)))
    Gd = np.diag(1.0 + 0.3 * (n - 1 - np.arange(n)))
    G = (Gd @ Xb + Xb @ Gd) / np.outer(s, s)
    assert min(np.linalg.eigvalsh(Xb / np.outer(s, s))[0], np.linalg.eigvalsh(G)[0]) < 0
    Xa = X.copy()
    Xa[-1, -1] = thr * (1 + 1e-6)
    G = (Gd @ Xa + Xa @ Gd) / np.outer(s, s)
    assert min(np.linalg.eigvalsh(Xa / np.outer(s, s))[0], np.linalg.eigvalsh(G)[0]) > 0


def test_block_rejects_multi_input_pair():
    from homdisc_cli.errors import DesignError

    A = np.zeros((2, 2))
    with pytest.raises(DesignError, match="single input"):
        design_controller(A, np.eye(2), -0.5, 1.0, method="block")


_SDP_CASES = [(n, mu, obj) for n in (6, 8, 10, 12) for mu in (-1.0, -0.5, -0.2, 0.05)
              for obj in ("max_margin", "min_cond", "feasibility")]


@pytest.mark.slow
@pytest.mark.parametrize(
    "n, mu, objective",
    [pytest.param(*c, marks=pytest.mark.xfail(reason="Clarabel's numerical limit at n = 12: "
                                                     "some objectives fail in every balancing "
                                                     "tried, which ones depends on the "
                                                     "machine (seen at -0.2/feasibility, "
                                                     "-0.5/feasibility, -1/min_cond)",
                                              strict=False))
     if c[0] == 12 else c for c in _SDP_CASES],
)
def test_sdp_long_chains_every_objective(n, mu, objective):
    """The SDP (in balanced coordinates when the plain one is inaccurate) succeeds for
    long chains with every objective, with the equality of (12) to 1e-8 relative, and
    the homogeneous norm works with a matrix far better conditioned than X."""
    A, B = chain(n)
    d = design_controller(A, B, mu, 1.0, objective=objective)
    R = d.A0 @ d.X + d.X @ d.A0.T + d.B @ d.Y + d.Y.T @ d.B.T + d.rho * (d.Gd @ d.X + d.X @ d.Gd.T)
    assert np.linalg.norm(R) <= 1e-8 * np.linalg.norm(d.X)
    x_min, g_min = _balanced_min_eigs(d)
    assert x_min > 0 and g_min > 0
    # the norm is evaluated consistently: ‖x‖_d of d(s)x is e^s ‖x‖_d (Lemma identity)
    rng = np.random.default_rng(n)
    x = rng.standard_normal(n)
    s = 0.7
    lhs = d.dil.lognorm(d.dil.apply(s, x))
    assert lhs == pytest.approx(d.dil.lognorm(x) + s, abs=1e-9)
