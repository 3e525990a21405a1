"""certify --verified: the ball-arithmetic proof of the k* = 1 condition (Theorem 5,
Remark 3). Every check here compares the proof with an independent computation (the
float certificate, the other enclosure formula, a perturbed design) so it can fail."""

from __future__ import annotations

import builtins
import dataclasses
import json

import numpy as np
import pytest
from conftest import CONFIGS

pytest.importorskip("flint")

from homdisc_cli.certificate import certify_design  # noqa: E402
from homdisc_cli.schemes.sampling import Sampler  # noqa: E402
from homdisc_cli.spec.config import load_spec  # noqa: E402
from homdisc_cli.synthesis.design import design_controller  # noqa: E402
from homdisc_cli.verified import arb as ab  # noqa: E402
from homdisc_cli.verified import verify_design  # noqa: E402
from homdisc_cli.verified.cover import FAILED, OPEN, PROVEN, check_cover, prove_k1  # noqa: E402
from homdisc_cli.verified.model import ArbModel  # noqa: E402


def _design(name):
    return design_controller(**load_spec(CONFIGS / f"{name}.yaml").design_kwargs())


def _float_delta(design, delta):
    """Float Δ(δ) = P − MᵀPM from the sampler (the float certificate's formula)."""
    hh = 1.0 / (abs(design.mu) * design.rho * design.n)
    M = Sampler(design, delta * hh).M(1.0)
    return design.P - M.T @ design.P @ M


@pytest.fixture(scope="module")
def remark_half():
    d = _design("paper_remark_n2_mu_half")
    with ab.precision(128):
        yield d, ArbModel(d)


def test_identities_exact_and_G0_exact(remark_half):
    _d, m = remark_half
    assert all(m.identities.values())
    assert m.Gd_source == "exact" and m.series is not None
    # ∫₀ⁿ g = 1: ũ_h → u as h → 0 (Proposition 1) in the series' first moment
    assert m.series["mu0"].contains(1)


def test_the_cover_encloses_delta_over_a_piece_by_the_taylor_model_of_E():
    """On the direct side the cover encloses Δ over a piece from the Taylor model of E
    (coefficients at the midpoint, Lagrange remainder): it must contain the direct
    form's thin enclosure of Δ at points of the piece (a different formula) and be
    narrower than the direct form over the whole piece, which wraps (paper_si_fxt below
    δ₀, where Δ is near singular)."""
    from homdisc_cli.verified.cover import delta_direct

    d = _design("paper_si_fxt")
    with ab.precision(128):
        m = ArbModel(d)
        for lo in (0.6, 0.75, 0.88):
            hi = lo + 1e-3
            S = delta_direct(m, lo, hi)
            W = m.Delta_direct(lo, hi)
            for x in (lo, lo + 3.7e-4, hi):
                pt = m.Delta_direct(x, x)
                lo_s, hi_s = ab.mid(S) - ab.rad(S), ab.mid(S) + ab.rad(S)
                lo_p, hi_p = ab.mid(pt) - ab.rad(pt), ab.mid(pt) + ab.rad(pt)
                assert np.all(lo_p <= hi_s) and np.all(lo_s <= hi_p)
            assert ab.rad(S).max() < ab.rad(W).max() / 100


@pytest.mark.parametrize("name", ["paper_remark_n2_mu_half", "paper_si_ft", "paper_si_fxt"])
def test_enclosures_contain_float_values(name):
    """Direct and scaled series enclosures of E(δ) = M_{δĥ}(1) − I agree with each other
    (two different formulas) and contain the float value up to its rounding."""
    d = _design(name)
    hh = 1.0 / (abs(d.mu) * d.rho * d.n)
    with ab.precision(128):
        m = ArbModel(d)
        for delta in (0.01, 0.3):
            Ef = Sampler(d, delta * hh).M(1.0) - np.eye(d.n)
            Ed = m.E_direct(delta, delta)
            Es = m.E_series(delta, delta)
            assert Ed.overlaps(Es)
            tol = 1e-9 * (1 + np.abs(Ef).max())  # float rounding (κ(δ)·eps)
            assert np.all(np.abs(ab.mid(Ed) - Ef) <= ab.rad(Ed) + tol)
            # an interval enclosure contains the point enclosures of its points
            Ei = m.E_direct(delta * 0.999, delta * 1.001)
            assert np.all(np.abs(ab.mid(Ei) - ab.mid(Ed)) <= ab.rad(Ei) + ab.rad(Ed))
            # Δ enclosure vs the float Δ
            D = m.Delta_direct(delta, delta)
            Dfl = _float_delta(d, delta)
            assert np.all(np.abs(ab.mid(D) - Dfl) <= ab.rad(D) + 1e-9 * (1 + np.abs(Dfl).max()))


def test_scaled_form_at_zero_is_the_lmi_margin(remark_half):
    d, m = remark_half
    D0 = m.D_series(0.0, 0.0)
    expect = d.rho * (d.P @ d.Gd + d.Gd.T @ d.P)
    assert np.allclose(ab.mid(D0), expect, rtol=1e-12, atol=1e-12)


def test_small_proof_remark_mu_half_and_margin_below_samples():
    """The Remark with μ = −1/2: k* = 1 proven on all of (0, 1]; the cover tiles [0, R];
    every proven margin is ≤ the float λ_min(Δ(δ))/δ at sample points of its piece."""
    d = _design("paper_remark_n2_mu_half")
    cert = certify_design(d, delta_points=20, sphere_points=10, k_max=1)
    rep = verify_design(d, cert.radius.value, cert.r_star, time_budget=600, refine=0.0)
    assert rep.proven and rep.verdict == "proven"
    assert rep.covered["R"] >= cert.r_star
    assert rep.covered[PROVEN] == [[0.0, rep.covered["R"]]]
    with ab.precision(128):
        m = ArbModel(d)
        # margins refined on (0, 0.3]; bounded by boxes, not by time
        cov = prove_k1(m, 0.3, time_budget=600, max_boxes=1000, refine=0.5)
    check_cover(cov)
    assert cov.proven and cov.margin is not None and cov.margin > 0
    for p in cov.pieces:
        for delta in np.linspace(max(p.lo, 1e-3), p.hi, 5):
            lam = np.linalg.eigvalsh(_float_delta(d, delta))[0]
            assert p.margin <= lam / delta * (1 + 1e-6) + 1e-12


def test_perturbed_gain_is_not_proven():
    """A deliberately wrong design: K scaled by 3 (the float grid finds λ_min < 0); the
    proof must not say proven and its failure interval must fail in floats too."""
    d = _design("paper_remark_n2")
    bad = dataclasses.replace(d, K=3.0 * d.K)
    deltas = np.linspace(0.05, 1.0, 20)
    lam = np.array([np.linalg.eigvalsh(_float_delta(bad, x))[0] for x in deltas])
    assert np.any(lam < 0)  # the test design really is bad
    rep = verify_design(bad, 1.0, 1.0, time_budget=60, max_boxes=100, refine=0.0)
    assert not rep.proven
    assert rep.failure is not None
    lo, hi = rep.failure["delta_interval"]
    for x in np.linspace(lo, hi, 4):
        assert np.linalg.eigvalsh(_float_delta(bad, x))[0] < 0
    assert rep.covered["failed"] or rep.failure["points"] >= 1


def test_bookkeeping_tiles_without_gaps_under_a_tiny_budget(remark_half):
    _d, m = remark_half
    cov = prove_k1(m, 1.0, max_boxes=7, refine=0.0)
    check_cover(cov)
    assert cov.exhausted == "boxes"
    assert not cov.proven
    total = sum(cov.measure(s) for s in (PROVEN, FAILED, OPEN))
    assert total == pytest.approx(1.0, abs=1e-15)
    assert cov.measure(OPEN) > 0


def test_cover_check_is_a_real_check(remark_half):
    """A gap, an overlap or an empty piece is an error (HomdiscError, not an assert that
    python -O removes): a δ left out of the cover must never be called proven."""
    import copy

    from homdisc_cli.errors import HomdiscError

    _d, m = remark_half
    cov = prove_k1(m, 1.0, max_boxes=7, refine=0.0)
    check_cover(cov)
    for mutate in ("gap", "overlap", "short"):
        bad = copy.deepcopy(cov)
        if mutate == "gap":
            bad.pieces[1].lo = 0.5 * (bad.pieces[1].lo + bad.pieces[1].hi)
        elif mutate == "overlap":
            bad.pieces[0].hi = bad.pieces[1].hi
        else:
            bad.R = 2.0
        with pytest.raises(HomdiscError, match="cover"):
            check_cover(bad)


def test_inexactly_nilpotent_plant_refused():
    """A = [[0, 1], [1e-9, 0]] is nilpotent only to rounding (A² = 1e-9 I): the proof's
    finite-sum enclosure of e^{hA} would not enclose anything, so it refuses."""
    from homdisc_cli.errors import HomdiscError

    d = design_controller(A=[[0.0, 1.0], [1e-9, 0.0]], B=[[0.0], [1.0]], mu=-0.5, rho=2.0)
    with pytest.raises(HomdiscError, match="A\\^n is not exactly 0"):
        verify_design(d, 1.0, 1.0, time_budget=1, max_boxes=5)


def test_statement_consistent_with_covered():
    """What the statement says was disproven is in ``covered`` (an interval in
    covered.failed, or a point in covered.failed_points)."""
    d = _design("paper_si_ft")
    cert = certify_design(d, delta_points=40, sphere_points=10, k_max=1)
    rep = verify_design(d, cert.radius.value, cert.r_star, time_budget=60, max_boxes=100,
                        refine=0.0)
    s, cov = rep.statement, rep.covered
    assert "disproven" in s
    if "single point" in s:
        assert cov["failed_points"]
        assert f"{cov['failed_points'][0]:.6g}" in s
    else:
        lo, hi = rep.failure["delta_interval"]
        assert [lo, hi] in [list(p) for p in cov["failed"]]
        assert f"[{lo:.6g}, {hi:.6g}]" in s


def test_failure_proof_paper_n3_k1():
    """Paper, n = 3, μ = −1/4: k* = 1 is false — proven by an interval on which one v has
    vᵀΔ(δ)v < 0, inside (0, r*] for every admissible radius; checked at a point by a
    separate point enclosure and against the float λ_min."""
    d = _design("paper_si_ft")
    cert = certify_design(d, delta_points=40, sphere_points=10, k_max=1)
    rep = verify_design(d, cert.radius.value, cert.r_star, time_budget=60, max_boxes=100,
                        refine=0.0)
    assert not rep.proven and rep.failure is not None
    f = rep.failure
    assert f["for_every_admissible_radius"]
    lo, hi = f["delta_interval"]
    assert hi <= rep.covered["R"]
    assert f["vT_Delta_v_upper"] < 0 if lo == hi else f["vT_Delta_v_over_vTv_delta_upper"] < 0
    v = np.array(f["v"])
    x = 0.5 * (lo + hi)
    with ab.precision(128):
        m = ArbModel(d)
        q = ab.quad_form(m.Delta_direct(x, x), v)
        assert q < 0  # a point enclosure: entirely negative
    assert np.linalg.eigvalsh(_float_delta(d, x))[0] < 0
    assert rep.radius["r_star_min"] is not None and lo < rep.radius["r_star_min"]


def test_cli_missing_extra_exit_2(cli, tmp_path, monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "flint" or name.startswith("flint."):
            raise ImportError("No module named 'flint'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    out = tmp_path / "o"
    r = cli("certify", CONFIGS / "paper_remark_n2.yaml", "--verified", "-o", out,
            "--no-progress")
    assert r.exit_code == 2
    assert "python-flint" in r.stderr and "homdisc[verified]" in r.stderr
    assert not out.exists()


def test_cli_verified_not_proven_exit_1(cli, tmp_path):
    """Grid holds (k* = 3 sampled) but the proof covers only k = 1, which fails: exit 1,
    the verdict says 'holds on the grid; proof covers …', never 'proven'."""
    out = tmp_path / "o"
    r = cli("certify", CONFIGS / "paper_si_ft.yaml", "--verified", "-o", out, "--no-progress",
            "--delta-points", 20, "--sphere-points", 50, "--k-max", 3, "--time-budget", 1,
            "--max-boxes", 100)
    assert r.exit_code == 1
    c = json.loads((out / "certificate.json").read_text())
    assert c["verdict"].startswith("holds on the grid; proof covers")
    assert c["proven"] is False
    # what is said about every sampling period stays a grid statement
    assert c["all_h"]["statement"].endswith("(evidence on a grid, not a proof).")
    v = c["verified"]
    for key in ("method", "statement", "covered", "boxes", "precision", "margin", "wall_s",
                "verdict"):
        assert key in v
    assert v["verdict"] != "proven"
    assert (out / "verified_cover.png").exists()


@pytest.mark.slow
def test_cli_verified_remark_proven(cli, tmp_path):
    """The target: the Remark (n = 2, μ = −1, ρ = 2) proven on all of (0, 1]."""
    out = tmp_path / "v"
    r = cli("certify", CONFIGS / "paper_remark_n2.yaml", "--verified", "-o", out,
            "--no-progress")
    assert r.exit_code == 0, r.stdout + r.stderr
    c = json.loads((out / "certificate.json").read_text())
    assert c["verdict"].startswith("proven")
    assert c["verified"]["verdict"] == "proven"
    assert c["verified"]["covered"]["proven"] == [[0.0, c["verified"]["covered"]["R"]]]
    assert c["verified"]["covered"]["R"] >= 1.0
    assert c["verified"]["margin"] <= c["k1"]["lambda_min_over_delta_min"]
    # every sampling period: now a consequence of the proof, not of the grid
    assert "not a proof" not in c["all_h"]["statement"]
    assert "proven in ball arithmetic" in c["all_h"]["statement"]


def test_the_proof_stops_when_decided_unless_the_margin_is_refined():
    """Deterministic (boxes, not seconds): without refinement the Remark's proof ends when
    every piece is decided, well inside a box budget that refinement uses up."""
    from homdisc_cli.verified import REFINE_FACTOR

    d = _design("paper_remark_n2")
    cert = certify_design(d, delta_points=20, sphere_points=10, k_max=1)
    cap = 4000
    plain = verify_design(d, cert.radius.value, cert.r_star, time_budget=600,
                          max_boxes=cap, refine=0.0)
    assert plain.proven and plain.boxes < cap
    refined = verify_design(d, cert.radius.value, cert.r_star, time_budget=600,
                            max_boxes=cap, refine=REFINE_FACTOR)
    assert refined.proven and refined.boxes >= cap  # refinement runs until the box budget
    assert refined.margin > plain.margin  # and sharpens the proven bound
