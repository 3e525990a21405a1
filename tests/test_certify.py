"""Certificate of Theorem thm:consistency (homdisc_cli.certificate, app_certify, CLI certify).

The independent references used here are deliberately naive: the trajectories Θ_k(δ,v)v
are re-simulated one by one with ``Sampler(design, δĥ).z`` (its own ZOH, W_h, flow) and
``Dilation.norm``; Δ(δ) is rebuilt from ``Sampler(design, δĥ).M(1)``; the radii are
re-checked with ``linalg.p_opnorm``.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from conftest import CONFIGS, chain3

from homdisc_cli.certificate import (
    AssumptionError,
    certify_design,
    delta_grid,
    lower_minus_radius,
    sphere_samples,
    theta_norms,
    upper_plus_radius,
)
from homdisc_cli.certificate.kernel import _Kernel
from homdisc_cli.core.flow import Flow
from homdisc_cli.core.linalg import p_opnorm
from homdisc_cli.schemes.sampling import Sampler
from homdisc_cli.spec.config import load_spec
from homdisc_cli.synthesis.design import design_controller, remark_XY

SMALL = dict(delta_points=10, sphere_points=25, k_max=5)
EPS = float(np.finfo(float).eps)
#: multiple of k·ε·κ allowed between the kernel's Θ_k and the independent closed loop (the
#: measured ratio is at most about 4 on both paper designs; 64 leaves a margin for other
#: CPUs and BLAS builds)
THETA_TOL_FACTOR = 64.0


def _design(name: str):
    return design_controller(**load_spec(CONFIGS / f"{name}.yaml").design_kwargs())


@pytest.fixture(scope="module")
def designs():
    return {
        name: _design(name)
        for name in ("paper_si_ft", "paper_si_fxt", "paper_remark_n2", "sdp_nilpotent_rotated")
    }


def remark_design(mu: float, rho: float = 2.0):
    X, Y = remark_XY(mu, rho)
    return design_controller([[0, 1], [0, 0]], [[0], [1]], mu, rho, X=X, Y=Y)


def hhat_of(d) -> float:
    return 1.0 / (abs(d.mu) * d.rho * d.n)


def brute_theta(d, deltas, V, k_max):
    """‖Θ_k(δ, v)v‖_d by direct simulation, one δ and one v at a time."""
    out = np.zeros((k_max, len(deltas), len(V)))
    for j, dl in enumerate(deltas):
        S = Sampler(d, dl * hhat_of(d))
        for q, v in enumerate(V):
            y = np.array(v, dtype=float)
            for k in range(k_max):
                y = S.z(y)
                out[k, j, q] = d.dil.norm(y)
    return out


def direct_M1(d, dl):
    return Sampler(d, dl * hhat_of(d)).M(1.0)


def worst_direction(d, M):
    """Unit-P-norm v maximizing ‖Mv‖ (top right singular vector in P-coordinates)."""
    T = d.dil.Ph @ M @ d.dil.Pmh
    _, _, Wt = np.linalg.svd(T)
    return d.dil.Pmh @ Wt[0]


# ----------------------------------------------------------------------------- Remark


@pytest.mark.parametrize("mu", [-1.0, -0.5])
def test_remark_r_star_one_and_lambda_min_positive(mu):
    """Remark rem:feas (μ = −1 and the caption's μ = −1/2, ρ = 2): r* = 1 and
    λ_min(Δ(δ)) > 0 on the grid of (0, 1]; hence k* = 1 and the certificate holds."""
    d = remark_design(mu)
    c = certify_design(d, delta_points=60, sphere_points=200, k_max=3)
    assert c.radius.name == "r_lower_minus" and not c.radius.is_bound
    assert c.r_star == pytest.approx(1.0, abs=1e-12)
    assert c.deltas[-1] == pytest.approx(1.0) and c.deltas[0] == pytest.approx(1e-3)
    assert np.all(c.lambda_min > 0)
    assert c.k1_holds and c.kstar == 1 and c.holds
    assert c.kstar_worst < 1
    # the normalized margin of k* = 1 is min λ_min(Δ(δ))/δ (a positive limit as δ → 0)
    assert c.margin == pytest.approx(float(np.min(c.lambda_min / c.deltas)), rel=1e-12)
    assert c.margin > 0
    # independent: Δ(δ) from a Sampler at h = δĥ, on a linear grid up to δ = 1
    for dl in np.linspace(0.02, 1.0, 15):
        M = direct_M1(d, dl)
        Dl = d.P - M.T @ d.P @ M
        assert np.linalg.eigvalsh(0.5 * (Dl + Dl.T))[0] > 0, dl
    # the sampled k = 1 test agrees with the exact one (‖x‖_d < 1 ⇔ ‖x‖ < 1)
    assert np.all(c.worst[0] < 1) and np.all(c.M_norm < 1)


def test_remark_configs_match_closed_form():
    for name, mu in (("paper_remark_n2", -1.0), ("paper_remark_n2_mu_half", -0.5)):
        d = _design(name)
        X, Y = remark_XY(mu, 2.0)
        np.testing.assert_allclose(d.X, X, atol=1e-12)
        c = certify_design(d, delta_points=20, sphere_points=20, k_max=2)
        assert c.r_star == pytest.approx(1.0) and c.k1_holds


# ----------------------------------------------------------------------------- radii


def test_lower_minus_radius_is_the_sup(designs):
    """r̲⁻ = sup{r ≤ 1 : max_i ‖F_ĥ^{i−1} d(ln r)‖ ≤ 1}, checked with p_opnorm."""
    d = designs["paper_si_ft"]
    S = Sampler(d, hhat_of(d))
    r = lower_minus_radius(S.Fh, d.dil)
    assert 0 < r < 1

    def phi(rr):
        return max(p_opnorm(np.linalg.matrix_power(S.Fh, i) @ d.dil.d(math.log(rr)), d.P)
                   for i in range(d.n))

    assert phi(r) <= 1.0
    assert phi(r * (1 + 1e-7)) > 1.0
    # its meaning (Lemma lem:hom_con_discr item 1): ‖x0‖_d ≤ r̲⁻ ⇒ x_k = 0 for k ≥ n
    V = sphere_samples(d.P, 50, seed=5)
    X0 = d.dil.apply(math.log(r), V)
    for x in X0:
        y = x
        for _ in range(d.n):
            y = S.z(y)
        assert d.dil.norm(y) < 1e-9


def test_upper_plus_radius_is_a_bound(designs):
    d = designs["paper_si_fxt"]
    S = Sampler(d, hhat_of(d))
    r = upper_plus_radius(S.Fh, S.Lh, d.dil)

    def psi(rr):
        return sum(p_opnorm(d.dil.d(-math.log(rr)) @ np.linalg.matrix_power(S.Fh, i) @ S.Lh, d.P)
                   for i in range(d.n))

    assert psi(r) <= 1.0
    assert psi(r / (1 + 1e-6) * (1 - 1e-7)) > 1.0
    # Lemma lem:hom_con_discr item 3: ‖x_k‖_d ≤ r̄⁺ for k ≥ n from any x0 (h = ĥ)
    rng = np.random.default_rng(1)
    for scale in (1e-3, 1.0, 1e3, 1e8):
        for x in scale * rng.standard_normal((10, d.n)):
            y = x
            for _ in range(d.n):
                y = S.z(y)
            assert d.dil.norm(y) <= r
    c = certify_design(d, delta_points=5, sphere_points=5, k_max=1)
    assert c.radius.name == "r_upper_plus_bound" and c.radius.is_bound
    assert c.radius.value == pytest.approx(r) and c.r_star == pytest.approx(r**d.mu)
    assert "bound" in c.radius.description


# ----------------------------------------------------------------------------- Θ_k vs brute force


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt", "sdp_nilpotent_rotated"])
def test_theta_matches_one_by_one_simulation(designs, name):
    d = designs[name]
    deltas = np.array([0.003, 0.07, 0.4, 0.95, 1.0, 1.3])
    V = sphere_samples(d.P, 8, seed=11)
    T = theta_norms(d, deltas, V, 6)
    B = brute_theta(d, deltas, V, 6)
    np.testing.assert_allclose(T, B, rtol=1e-7, atol=1e-6)


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt"])
def test_certificate_against_independent_computation(designs, name):
    """The paper's n = 3 examples: k* = 1 fails (λ_min(Δ) < 0 somewhere, with a concrete
    sphere point whose ‖Θ_1 v‖_d ≥ 1) and k* found > 1 — both re-derived here by direct
    simulation of the consistent controller at h = δĥ from the same sphere points."""
    d = designs[name]
    c = certify_design(d, **SMALL)
    deltas, k_max = c.deltas, c.k_max
    # k = 1: Δ(δ) from Sampler(δĥ).M(1)
    lam = []
    for dl in deltas:
        M = direct_M1(d, dl)
        Dl = d.P - M.T @ d.P @ M
        lam.append(np.linalg.eigvalsh(0.5 * (Dl + Dl.T))[0])
    np.testing.assert_allclose(c.lambda_min, lam, rtol=1e-7, atol=1e-9)
    assert not c.k1_holds and np.min(lam) < 0
    # Θ_k: same sphere samples + each δ's worst k = 1 direction, simulated one by one
    V = sphere_samples(d.P, SMALL["sphere_points"], seed=0)
    B = brute_theta(d, deltas, V, k_max)
    extra = np.stack([
        brute_theta(d, [dl], [worst_direction(d, direct_M1(d, dl))], k_max)[:, 0, 0]
        for dl in deltas
    ], axis=1)
    worst = np.maximum(B.max(axis=2), extra)
    np.testing.assert_allclose(c.worst, worst, rtol=1e-7, atol=1e-6)
    # a concrete counterexample to k* = 1, and the sampled k = 1 test agrees with Δ(δ)
    j = int(np.argmin(lam))
    assert extra[0, j] > 1.0
    assert np.array_equal(c.worst[0] < 1, np.array(lam) > 0)
    # k* found: the first k with every value < 1 (k = 1 also needs λ_min > 0)
    ok = [bool(np.all(worst[k] < 1)) and (k > 0 or np.min(lam) > 0) for k in range(k_max)]
    expected = next((k + 1 for k in range(k_max) if ok[k]), None)
    assert expected is not None and expected > 1
    assert c.kstar == expected and c.holds
    # worst: grid maximum or above it (the refinement only climbs from grid points)
    assert c.kstar_worst >= worst[expected - 1].max() * (1 - 1e-9)
    r = c.refined[expected]
    assert r["k"] == expected and c.deltas[0] <= r["delta"] <= c.deltas[-1]
    # the refined point is a real trajectory: recompute it by brute force
    v = np.array(r["v"])
    assert float(np.sqrt(v @ d.P @ v)) == pytest.approx(1.0, rel=1e-12)
    again = brute_theta(d, [r["delta"]], [v], expected)[expected - 1, 0, 0]
    assert again == pytest.approx(r["worst"], rel=1e-7)
    assert c.margin == pytest.approx(min(float(np.min((1 - worst[expected - 1]) / c.deltas)),
                                         (1 - r["worst"]) / r["delta"]), rel=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("name, kstar", [("paper_si_ft", 3), ("paper_si_fxt", 3)])
def test_paper_examples_full_grid(designs, name, kstar):
    c = certify_design(designs[name])
    assert not c.k1_holds
    assert c.kstar == kstar and c.holds and c.kstar_worst < 1 and c.margin > 0


# ----------------------------------------------------------------------------- symmetry


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt", "paper_remark_n2"])
def test_invariant_under_dilation_symmetry(designs, name):
    """Lemma lem:hom_z: certifying at the base step h (the spec's, or any) and at ĥ gives
    the same certificate (δ in units of ĥ)."""
    d = designs[name]
    h_spec = load_spec(CONFIGS / f"{name}.yaml").h
    a = certify_design(d, **SMALL)
    for h in (h_spec, 3.7 * hhat_of(d)):
        b = certify_design(d, h=h, **SMALL)
        assert b.base_step == h
        assert b.r_star == pytest.approx(a.r_star, rel=1e-9)
        np.testing.assert_allclose(b.deltas, a.deltas, rtol=1e-9)
        np.testing.assert_allclose(b.lambda_min, a.lambda_min, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(b.worst, a.worst, rtol=1e-6, atol=1e-7)
        assert (b.holds, b.k1_holds, b.kstar) == (a.holds, a.k1_holds, a.kstar)
        assert b.verdict == a.verdict


def test_radius_at_h_scales_with_hhat_over_h(designs):
    d = designs["paper_si_ft"]
    c = certify_design(d, delta_points=4, sphere_points=4, k_max=1)
    c.set_sampling_period(0.05)
    want = c.radius.value * (c.hhat / 0.05) ** (1 / d.mu)
    assert c.radius_at_h["value"] == pytest.approx(want)
    # meaning: from ‖x0‖_d ≤ that value, the consistent loop at h = 0.05 is at 0 after n steps
    S = Sampler(d, 0.05)
    for v in sphere_samples(d.P, 20, seed=2):
        y = d.dil.apply(math.log(c.radius_at_h["value"]), v)
        for _ in range(d.n):
            y = S.z(y)
        assert d.dil.norm(y) < 1e-6 * c.radius_at_h["value"]


# ----------------------------------------------------------------------------- robustness


def test_kernel_lognorm_edge_states(designs):
    """Zero, tiny, huge, NaN, inf states: 0 / fallback / diverged, never a crash; finite
    ones agree with Dilation.lognorm."""
    d = designs["paper_si_ft"]
    fl = Flow(d)
    ker = _Kernel(d, fl, Sampler(d, hhat_of(d), flow=fl), np.array([1.0]))
    Y = np.array([
        [0.0, 0.0, 0.0], [1e-290, 0.0, 1e-300], [1e-200, 0.0, 1e-210], [0.3, -0.2, 0.1],
        [1e150, 2e149, -1e148], [np.nan, 0, 0], [np.inf, 1, 0], [1e290, 0, 0],
    ])
    with np.errstate(invalid="ignore"):
        C = [(Y @ ker.Vinv.T)[:, i][None, :] for i in range(3)]
        s, Z, zero, bad = ker.lognorm(C, np.zeros((1, len(Y))), np.ones((1, len(Y)), bool))
    assert zero[0].tolist() == [True, True, False, False, False, False, False, False]
    assert bad[0].tolist() == [False] * 5 + [True, True, True]
    ref = d.dil.lognorm(Y[2:5])  # 1e-200 and 1e150: outside the fast path
    np.testing.assert_allclose(s[0, 2:5], ref, rtol=1e-12)
    yproj = np.stack([z[0, 2:5] for z in Z], axis=1) @ ker.V.T
    np.testing.assert_allclose(d.dil.pnorm(yproj), 1.0, rtol=1e-12)


def test_trajectories_reaching_zero_have_value_zero(designs):
    """μ < 0, δ ≥ 1: Q_{nδĥ}(1) = 0, y_k = F^k v reaches 0 after n steps (norm ≈ 0)."""
    d = designs["paper_remark_n2"]
    T = theta_norms(d, [1.0], sphere_samples(d.P, 30, seed=4), 6)
    assert np.all(np.isfinite(T))
    assert np.all(T[d.n :] < 1e-6)


def test_deterministic_and_seeded(designs):
    d = designs["paper_si_fxt"]
    a = certify_design(d, seed=3, **SMALL)
    b = certify_design(d, seed=3, **SMALL)
    np.testing.assert_array_equal(a.worst, b.worst)
    V1, V2 = sphere_samples(d.P, 10, 1), sphere_samples(d.P, 10, 2)
    assert not np.allclose(V1, V2)
    np.testing.assert_allclose(np.einsum("ki,ij,kj->k", V1, d.P, V1), 1.0, rtol=1e-14)


def test_delta_grid():
    g = delta_grid(2.5, 7, 1e-2)
    assert g[0] == pytest.approx(0.025) and g[-1] == 2.5
    assert np.allclose(np.diff(np.log(g)), np.log(100) / 6)


# ----------------------------------------------------------------------------- assumptions


def test_assumption1_violations_raise():
    # harmonic oscillator: controllable, the design succeeds (Y0 ≠ 0), A not nilpotent
    d = design_controller([[0, 1], [-1, 0]], [[0], [1]], -0.5, 1.0)
    with pytest.raises(AssumptionError, match="Assumption 1.*not nilpotent"):
        certify_design(d, **SMALL)


# ----------------------------------------------------------------------------- dict / app / CLI


def test_to_dict_spec_keys(designs):
    c = certify_design(designs["paper_si_ft"], **SMALL)
    dd = c.to_dict()
    for key in ("hhat", "r_star", "radius", "F_nilpotency_residual", "k1", "kstar", "verdict",
                "holds"):
        assert key in dd
    assert set(dd["radius"]) >= {"name", "value", "is_bound", "description"}
    assert set(dd["k1"]) >= {"holds", "lambda_min_min", "delta_at_min"}
    assert set(dd["kstar"]) >= {"found", "margin", "delta_points", "sphere_points", "k_max",
                                "per_k"}
    assert len(dd["kstar"]["per_k"]) == SMALL["k_max"]
    assert dd["F_nilpotency_residual"] < 1e-10
    json.dumps(dd, allow_nan=False)
    v = dd["verdict"]
    assert "holds on a grid of 10 δ × 25 sphere points" in v
    assert "not a proof" in v and "proven" not in v


def test_cli_certify_holds_writes_files(cli, tmp_path):
    out = tmp_path / "out"
    r = cli("certify", CONFIGS / "paper_remark_n2.yaml", "-o", out, "--delta-points", 15,
            "--sphere-points", 30, "--k-max", 2, "--no-progress")
    assert r.exit_code == 0, r.stderr
    assert "holds on a grid of 15 δ × 30 sphere points" in " ".join(r.stdout.split())
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["holds"] is True and cert["r_star"] == pytest.approx(1.0)
    assert cert["kstar"]["found"] == 1 and cert["kstar"]["delta_points"] == 15
    assert cert["radius_at_h"]["h"] == 0.05
    lines = (out / "lambda_min.csv").read_text().splitlines()
    assert lines[0] == "delta,lambda_min" and len(lines) == 16
    assert (out / "theta_worst.csv").read_text().splitlines()[0] == "delta,k1,k2"
    for f in ("lambda_min.png", "theta_worst.png"):
        assert (out / f).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_certify_not_found_exit_1(cli, tmp_path):
    """k_max = 1 for the paper's μ = −1/4 example: k* = 1 fails → exit 1, files written."""
    out = tmp_path / "out"
    r = cli("certify", CONFIGS / "paper_si_ft.yaml", "-o", out, "--delta-points", 10,
            "--sphere-points", 20, "--k-max", 1, "--no-progress")
    assert r.exit_code == 1
    assert "does not hold" in r.stderr
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["holds"] is False and cert["kstar"]["found"] is None
    assert "does not hold on a grid" in cert["verdict"]


def test_cli_certify_non_nilpotent_plant(cli, write_spec, tmp_path):
    """A not nilpotent (harmonic oscillator): certified at the spec's h on a range of ‖x‖_d
    (plant "general"); --verified (integrator chains only) is refused with exit 2 before
    anything is written."""
    spec = chain3(A=[[0, 1], [-1, 0]], B=[[0], [1]], mu=-0.5,
                  simulation={"x0": [1, 0], "t_final": 1.0},
                  certify={"delta_points": 10, "sphere_points": 50, "k_max": 3})
    out = tmp_path / "out"
    r = cli("certify", write_spec(spec), "-o", out, "--no-progress")
    assert r.exit_code in (0, 1)
    cert = json.loads((out / "certificate.json").read_text())
    assert cert["plant"] == "general" and cert["h"] == 0.05
    out2 = tmp_path / "out2"
    r = cli("certify", write_spec(spec), "-o", out2, "--verified")
    assert r.exit_code == 2
    assert "integrator chains" in r.stderr
    assert not out2.exists()


def test_cli_certify_spec_section_and_overrides(cli, write_spec, tmp_path):
    spec = yaml.safe_load((CONFIGS / "paper_remark_n2.yaml").read_text())
    spec["certify"] = {"delta_points": 9, "sphere_points": 11, "k_max": 2, "seed": 4}
    p = write_spec(spec)
    r = cli("certify", p, "-o", tmp_path / "a", "--no-progress")
    assert r.exit_code == 0
    ks = json.loads((tmp_path / "a" / "certificate.json").read_text())["kstar"]
    assert (ks["delta_points"], ks["sphere_points"], ks["k_max"], ks["seed"]) == (9, 11, 2, 4)
    r = cli("certify", p, "-o", tmp_path / "b", "--k-max", 3, "--seed", 1, "--no-progress")
    ks = json.loads((tmp_path / "b" / "certificate.json").read_text())["kstar"]
    assert (ks["delta_points"], ks["k_max"], ks["seed"]) == (9, 3, 1)


def test_run_certify_multi_input(tmp_path):
    from homdisc_cli.app.certify import run_certify

    s = load_spec(CONFIGS / "paper_cascade.yaml")
    cert, code = run_certify(s, tmp_path, delta_points=6, sphere_points=8, k_max=4,
                             progress=False)
    assert cert["multi_input"] is True and len(cert["blocks"]) == 2
    assert code == (0 if cert["holds"] else 1)
    for b in cert["blocks"]:
        assert b["kstar"]["delta_points"] == 6 and b["radius_at_h"]["h"] == s.h
    assert (tmp_path / "lambda_min_block2.csv").exists()
    assert (tmp_path / "theta_worst_block1.png").exists()


# ----------------------------------------------------------------------------- small δ


@pytest.mark.parametrize("name", ["paper_si_ft", "sdp_chain4_ft", "sdp_nilpotent_rotated"])
def test_small_delta_no_cancellation(name):
    """As δ → 0, Θ_1(δ,v)v → x(δĥ) of the continuous loop, so (1 − ‖Θ_1 v‖_d)/δ → ρĥ for
    every v. The direct formula F_δ y + L_δ Q y loses ~(n−1)·log10(1/δ) digits (its two
    terms grow like δ^{−(n−1)}); the quadrature form used on those rows does not."""
    d = _design(name)
    V = sphere_samples(d.P, 40, seed=9)
    deltas = np.array([1e-7, 1e-6, 1e-5])
    T = theta_norms(d, deltas, V, 2)
    rate = (1.0 - T[0]) / deltas[:, None]
    np.testing.assert_allclose(rate, d.rho * hhat_of(d), rtol=2e-4)
    rate2 = (1.0 - T[1]) / (2 * deltas[:, None])
    np.testing.assert_allclose(rate2, d.rho * hhat_of(d), rtol=4e-4)
    c = certify_design(d, delta_points=30, sphere_points=30, k_max=4, delta_min_fraction=1e-7)
    assert np.all(c.lambda_min[:8] > 0)  # λ_min(Δ(δ)) > 0 for small δ, ≈ linear in δ
    r = c.lambda_min[:8] / c.deltas[:8]
    assert np.all(np.abs(r / r[0] - 1) < 1e-3)
    assert not np.any([np.any(c.unresolved(k)) for k in range(1, 5)])


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt", "sdp_chain4_ft"])
def test_quadrature_and_direct_forms_agree(name, monkeypatch):
    """Where both are accurate (moderate δ) the two forms of ũ_h give the same Θ_k."""
    import homdisc_cli.core.flow as fm

    d = _design(name)
    V = sphere_samples(d.P, 20, seed=2)
    deltas = np.array([0.003, 0.01, 0.03])
    monkeypatch.setattr(fm, "QUAD_PREFER", 0.0)  # never the quadrature form
    Td = theta_norms(d, deltas, V, 6)
    monkeypatch.setattr(fm, "QUAD_PREFER", math.inf)  # wherever it is accurate
    Tq = theta_norms(d, deltas, V, 6)
    tol = 1e-9 if d.n == 3 else 1e-6
    np.testing.assert_allclose(Tq, Td, atol=tol, rtol=0)


def _norm_by_bisection(Gd, P, x) -> float:
    """‖x‖_d from its definition (the r with ‖d(−ln r)x‖_P = 1), by bisection on s = ln r with
    scipy's matrix exponential: no code of homdisc's dilation."""
    from scipy.linalg import expm

    def f(s):
        y = expm(-s * Gd) @ x
        return float(y @ P @ y) - 1.0

    lo, hi = -50.0, 50.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(mid) > 0:  # ‖d(−s)x‖_P decreases in s
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


@pytest.mark.parametrize("name", ["paper_si_ft", "paper_si_fxt"])
def test_theta_against_a_high_precision_closed_loop(designs, name):
    """‖Θ_k(δ, v)v‖_d of the certificate kernel against the closed loop built independently:
    the zero-order hold from scipy's expm of the augmented matrix [[A, B], [0, 0]]h, the
    consistent control from the Arb reference (tests/hp_reference.py) and the norm by
    bisection on its definition."""
    pytest.importorskip("flint")
    from hp_reference import Reference
    from scipy.linalg import expm

    d = designs[name]
    n = d.n
    deltas = np.array([0.05, 0.5, 1.0])
    V = sphere_samples(d.P, 3, seed=5)
    K = 3
    T = theta_norms(d, deltas, V, K)
    for j, dl in enumerate(deltas):
        h = dl * hhat_of(d)
        aug = np.zeros((n + 1, n + 1))
        aug[:n, :n], aug[:n, n:] = d.A * h, np.asarray(d.B).reshape(n, 1) * h
        E = expm(aug)
        Ah, Bh = E[:n, :n], E[:n, n]
        ref = Reference(d, h)
        for q, v in enumerate(V):
            y = np.array(v, dtype=float)
            kappa = 1.0
            for k in range(K):
                a, b = Ah @ y, Bh * ref.u(y)
                y = a + b
                if not np.any(y):
                    assert T[k, j, q] == 0.0
                    continue
                # each step rounds the sum A_h y + B_h u, whose terms cancel: its
                # componentwise condition κ bounds the step's relative error by a few ε·κ
                # (in the kernel and in this reference alike); after k steps the error is
                # at most about k·ε·max κ
                kappa = max(kappa, float(np.linalg.norm(np.abs(a) + np.abs(b))
                                         / np.linalg.norm(y)))
                tol = THETA_TOL_FACTOR * (k + 1) * EPS * kappa
                assert T[k, j, q] == pytest.approx(_norm_by_bisection(d.Gd, d.P, y), rel=tol)
