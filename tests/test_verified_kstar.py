"""certify --verified for k > 1 (homdisc_cli.verified.kstar): every enclosure is compared
with an independent float computation (the certificate's kernel, dilation.hnorm, the
direct form of E), the small-δ argument with float trajectories, the bookkeeping with a
replay that is tampered with, and a k the grid rejects must never be proven."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import CONFIGS, config_design, unit_samples

pytest.importorskip("flint")

from flint import arb, arb_mat  # noqa: E402

from homdisc_cli.certificate.driver import theta_norms  # noqa: E402
from homdisc_cli.core.dilation import hnorm  # noqa: E402
from homdisc_cli.errors import HomdiscError  # noqa: E402
from homdisc_cli.spec.config import load_spec  # noqa: E402
from homdisc_cli.synthesis.design import design_controller  # noqa: E402
from homdisc_cli.verified import arb as ab  # noqa: E402
from homdisc_cli.verified import kstar as ks  # noqa: E402
from homdisc_cli.verified.cover import prove_k1  # noqa: E402
from homdisc_cli.verified.model import ArbModel  # noqa: E402

# float Θ_k and ‖·‖_d are accurate to a small multiple of eps·κ; these designs have
# κ ≲ 1e4 (P's condition number), so 1e-9 relative is a wide but meaningful margin
FLOAT_TOL = 1e-9


_design = config_design


@pytest.fixture(scope="module", params=["paper_si_ft", "paper_si_fxt"])
def model(request):
    d = _design(request.param)
    with ab.precision(128):
        yield d, ArbModel(d)


_unit_samples = unit_samples


def test_log_dnorm_encloses_the_float_norm(model):
    d, m = model
    fr = ks.Frame(m)
    rng = np.random.default_rng(1)
    for _ in range(20):
        y = rng.standard_normal(d.n) * 10.0 ** rng.uniform(-3, 3)
        with ab.precision(128):
            L = ks.log_dnorm(fr, ab.mat(y[:, None]))
        ref = math.log(float(hnorm(y, d.Gd, d.P)))
        assert L.rad() < 1e-12
        # the float norm is of the stored G_d (≤ 2e-16 from the exact one)
        assert abs(float(L.mid()) - ref) <= FLOAT_TOL * max(1.0, abs(ref)) + float(L.rad())


def test_log_dnorm_of_a_ball_contains_its_points(model):
    d, m = model
    fr = ks.Frame(m)
    rng = np.random.default_rng(2)
    y = rng.standard_normal(d.n)
    r = 1e-3
    with ab.precision(128):
        yb = arb_mat([[ab.interval(v - r, v + r)] for v in y])
        L = ks.log_dnorm(fr, yb)
    for _ in range(20):
        p = y + rng.uniform(-r, r, d.n)
        assert L.contains(arb(math.log(float(hnorm(p, d.Gd, d.P)))))


def test_theta_enclosure_contains_the_certificate_kernel(model):
    """The unit-sphere recursion (homogeneity) against the float certificate's own
    trajectories ‖Θ_k(δ, v)v‖_d at random (δ, v)."""
    d, m = model
    fr = ks.Frame(m)
    V = _unit_samples(d, 6, 3)
    deltas = np.array([0.07, 0.35, 0.9, 1.3])
    ref = theta_norms(d, deltas, V, 3)  # (k, δ, v)
    for j, delta in enumerate(deltas):
        for i, v in enumerate(V):
            with ab.precision(128):
                logs = ks.theta_log(fr, float(delta), float(delta), ab.mat(v[:, None]), 3)
            assert logs is not None
            for k in range(len(logs)):
                if ks.is_upper_only(logs[k]):  # may reach the origin: only an upper end
                    assert k == len(logs) - 1
                    # near 0 the float state is round-off: its error ≲ κ·eps·‖M‖ ≲ 1e-9
                    # (P-norm), i.e. ln‖·‖_d ≲ ln(1e-9)/β̄ < −10 for these designs
                    lr = math.log(ref[k, j, i]) if ref[k, j, i] > 0 else -math.inf
                    assert lr <= ab.upper(logs[k]) + FLOAT_TOL * 10 or lr < -10
                    continue
                lr = math.log(ref[k, j, i])
                assert abs(float(logs[k].mid()) - lr) <= FLOAT_TOL * 10 + float(logs[k].rad())


def test_taylor_model_agrees_with_the_direct_form(model):
    """E(δ) from the Taylor model and from the direct form (different formulas) overlap
    at points; E'(δ) contains a central difference of the direct form up to its O(h²)."""
    d, m = model
    with ab.precision(128):
        for x in (0.2, 0.6, 0.95, 1.4):
            E, dE = ks.E_dE_taylor(m, arb(x))
            Ed = m.E_direct(x, x)
            assert np.all(np.abs(ab.mid(E) - ab.mid(Ed)) <= ab.rad(E) + ab.rad(Ed) + 1e-25)
            h = 1e-6
            fd = (ab.mid(m.E_direct(x + h, x + h)) - ab.mid(m.E_direct(x - h, x - h))) / (2 * h)
            assert np.allclose(ab.mid(dE), fd, rtol=1e-6, atol=1e-6)
            # the enclosure over an interval contains the point values inside it
            Ei, dEi = ks.E_dE_taylor(m, ab.interval(x, x + 1e-3))
            for t in (x, x + 4e-4, x + 1e-3):
                Et = ab.mid(m.E_direct(t, t))
                assert np.all(np.abs(Et - ab.mid(Ei)) <= ab.rad(Ei) + 1e-25)


def test_box_enclosure_contains_sampled_trajectories(model):
    """The mean-value enclosure of a (δ, face) box contains ln‖Θ_k v‖_d at points of it."""
    d, m = model
    fr = ks.Frame(m)
    box = ks.Box(5, (0.3, 0.3001), ((0.1, 0.1005), (0.2, 0.2005)))
    with ab.precision(128):
        L = ks.enclose_box(fr, box, 2)
        assert L is not None
        rng = np.random.default_rng(4)
        for _ in range(8):
            dd = rng.uniform(*box.d)
            x = [rng.uniform(a, b) for a, b in box.x]
            u = ks.face_vector(fr, 5, [(t, t) for t in x])
            v = np.array([float(u[i, 0].mid()) for i in range(d.n)])
            ref = theta_norms(d, [dd], v[None, :], 2)[1, 0, 0]
            assert L.contains(arb(math.log(ref))) or abs(
                float(L.mid()) - math.log(ref)) <= float(L.rad()) + 1e-8


@pytest.fixture(scope="module")
def small_delta(model):
    """(δ₀, c): k = 1 proven on (0, δ₀] by a cover of (0, 0.12], and for μ < 0 the proven
    lower bound c of the one-step ratio there (None for μ > 0)."""
    d, m = model
    with ab.precision(128):
        cov = prove_k1(m, 0.12, time_budget=600, max_boxes=5000)
        pr = cov.covered("proven")
        assert pr and pr[0][0] == 0.0
        d0 = pr[0][1]
        return d0, (ks.one_step_ratio_lower(m, d0) if m.mu_f < 0 else None)


def test_small_delta_lemma_on_the_shipped_configs(model, small_delta):
    """k = 1 proven on (0, δ₀] gives k on (0, δ₁]; the proven one-step ratio c (μ < 0)
    must bound sampled ratios from below and sampled ‖Θ_k v‖_d below δ₁ must be < 1."""
    d, m = model
    d0, c = small_delta
    with ab.precision(128):
        d1 = ks.small_delta_end(m, d0, 3, c)
    assert d1 is not None and 0 < d1 <= d0
    V = _unit_samples(d, 200, 5)
    deltas = np.linspace(d1 / 50, d1, 12)
    th = theta_norms(d, deltas, V, 3)
    assert np.all(th < 1.0)
    if m.mu_f < 0:
        assert 0 < c < 1
        ratio = theta_norms(d, np.linspace(d0 / 50, d0, 12), V, 1)[0]
        assert ratio.min() >= c
        assert d1 < d0
    else:
        assert d1 == d0


def test_bookkeeping_replay_catches_gaps(model):
    d, m = model
    # a δ-range where k = 2 is not decided in 60 boxes (paper_si_fxt: k = 1 holds up to
    # δ ≈ 1.2, where the ratio table proves k = 2 in the first boxes; above, it does not)
    lo, hi = (0.2, 0.4) if d.mu < 0 else (1.3, 1.5)
    with ab.precision(128):
        done, splits, roots, ev, stopped, disp = ks.branch_and_bound(
            m, 2, lo, hi, 60, deadline=float("inf"), initial_delta_pieces=2)
    final = [b for b, _, _ in done]
    assert ev == 60 and stopped == "boxes" and splits
    ks.check_boxes(roots, splits, final, d.n, lo, hi)
    # exact volume: the leaves tile the domain
    assert sum(b.volume() for b in final) == sum(b.volume() for b in roots)
    with pytest.raises(HomdiscError):
        ks.check_boxes(roots, splits, final[1:], d.n, lo, hi)  # a box dropped
    p, dim, left, right = splits[0]
    bad = ks.Box(left.face, left.d, tuple((a, 0.5 * (a + b)) for a, b in left.x))
    with pytest.raises(HomdiscError):
        ks.check_boxes(roots, [(p, dim, bad, right)] + splits[1:], final, d.n, lo, hi)
    with pytest.raises(HomdiscError):
        ks.check_boxes(roots[1:], splits, final, d.n, lo, hi)  # a root missing


def test_the_searched_faces_and_their_negatives_cover_the_sphere_with_equal_norms(model):
    """The branch and bound searches only the faces x_i = +1 (``search_faces``); that is a
    proof for the whole sphere only if the closed loop is odd. Checked two ways that could
    fail: the float kernel gives ‖Θ_k(δ, −v)(−v)‖_d = ‖Θ_k(δ, v)v‖_d exactly (IEEE rounding
    is symmetric under negation, so every operation maps −y to minus its value), and the
    ball recursion at the point x of an odd face and at −x on the even face gives
    overlapping thin balls."""
    d, m = model
    n = d.n
    faces = list(ks.search_faces(n))
    assert faces == list(range(0, 2 * n, 2))
    V = _unit_samples(d, 64, 3)
    deltas = np.array([0.3, 0.9, 1.5])
    a, b = theta_norms(d, deltas, V, 3), theta_norms(d, deltas, -V, 3)
    fin = np.isfinite(a) & (a > 0)
    assert fin.any()
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(4)
    with ab.precision(128):
        fr = ks.Frame(m)
        for _ in range(4):
            f = 2 * int(rng.integers(0, n)) + 1  # an odd face: coordinate f // 2 is −1
            p = rng.uniform(-0.9, 0.9, n - 1)
            dd = float(rng.uniform(0.2, 1.2))
            L_odd = _point_log(fr, dd, f, [dd, *p], k=2)
            L_even = _point_log(fr, dd, f - 1, [dd, *(-p)], k=2)
            assert L_odd.rad() < 1e-20 and L_even.rad() < 1e-20
            assert L_odd.overlaps(L_even)


def test_the_k1_cover_for_k_gt_1_stops_above_its_first_proven_range():
    """Where k > 1 follows, the k = 1 cover is wanted only for its first proven range
    (0, δ₀]: taken from the left, it must end with the same δ₀ as the full cover, with
    fewer pieces evaluated, and classify nothing above it as proven."""
    d = _design("paper_si_ft")
    with ab.precision(128):
        m = ArbModel(d)
        full = prove_k1(m, 0.25, time_budget=600, max_boxes=20000)
        short = prove_k1(m, 0.25, time_budget=600, max_boxes=20000, prefix_only=True)
    first = full.covered("proven")[0]
    assert first[0] == 0.0 and first[1] < 0.25  # k = 1 fails above δ₀ here
    assert short.covered("proven") == [first]
    assert short.boxes < full.boxes
    for lo, _hi in short.covered("open") + short.covered("failed"):
        assert lo >= first[1]


def test_a_k_the_grid_rejects_is_disproven_never_proven():
    """paper_si_ft: the grid's k* is 3 and k = 2 fails (max ‖Θ_2 v‖_d ≈ 1.22 at δ = R);
    the prover must end k = 2 with a failure proof whose point the float kernel confirms."""
    d = _design("paper_si_ft")
    with ab.precision(128):
        m = ArbModel(d)
        cov = prove_k1(m, 0.12, time_budget=600, max_boxes=5000)
        res = ks.prove_kstar(m, 1.4417, cov, k_max=2, max_boxes=3000,
                             deadline=float("inf"), k_grid=3)
    assert res.k == 2 and res.verdict == ks.DISPROVEN
    w = res.witness
    assert w["norm_lower"] >= 1.0
    v = np.array(w["v_mid"])
    ref = theta_norms(d, [w["delta"][0]], v[None, :], 2)[1, 0, 0]
    assert ref >= 1.0


def test_the_proof_says_open_when_the_budget_ends():
    """With a tiny box budget nothing beyond the small-δ end is proven: verdict open,
    stopped by the boxes, never proven."""
    d = _design("paper_si_fxt")
    with ab.precision(128):
        m = ArbModel(d)
        cov = prove_k1(m, 0.5, time_budget=600, max_boxes=5000)
        res = ks.prove_kstar(m, 2.0217, cov, k_max=3, max_boxes=300,
                             deadline=float("inf"), k_min=3)
    assert res.verdict == ks.OPEN and res.stopped_by == "boxes"
    assert res.boxes <= 300
    out = res.to_dict()
    for key in ("k", "verdict", "covered", "margin", "boxes", "stopped_by"):
        assert key in out


@pytest.mark.slow
def test_cli_paper_si_ft_kstar_section(cli, tmp_path):
    """The CLI on the paper's n = 3 example: verified.kstar is written with the fixed keys;
    k = 2 is disproven with a witness; k = 3 is not called proven unless every box is."""
    out = tmp_path / "o"
    r = cli("certify", CONFIGS / "paper_si_ft.yaml", "--verified", "-o", out, "--no-progress",
            "--time-budget", 40)
    c = __import__("json").loads((out / "certificate.json").read_text())
    ksec = c["verified"]["kstar"]
    for key in ("k", "verdict", "covered", "margin", "boxes", "stopped_by"):
        assert key in ksec
    assert ksec["tried"][0]["k"] == 2 and ksec["tried"][0]["verdict"] == "disproven"
    assert ksec["tried"][0]["witness"]["norm_lower"] >= 1.0
    if ksec["verdict"] == "proven":
        assert ksec["covered"]["branch_and_bound"]["boxes_final"]["open"] == 0
        assert r.exit_code == 0
    else:
        assert r.exit_code == 1 and c["proven"] is False


# ------------------------------------------------------------------ the centred enclosure
def _point_log(fr, d, face, p, k=3):
    """ln‖Θ_k(δ, v(p))v(p)‖_d at one point by the thin ball recursion (128 bits)."""
    u = ks.face_vector(fr, face, [(t, t) for t in p[1:]])
    return ks.theta_log(fr, p[0], p[0], u, k)[-1]


def _random_boxes(seed, N, widths):
    rng = np.random.default_rng(seed)
    for _ in range(N):
        w = float(rng.choice(widths))
        dc = float(rng.uniform(0.12, 1.0))
        face = int(rng.integers(0, 6))
        xc = rng.uniform(-0.9, 0.9, 2)
        yield ks.Box(face, (dc - w / 2, dc + w / 2),
                     tuple((float(x - w / 2), float(x + w / 2)) for x in xc))


def test_centred_enclosure_contains_point_trajectories(model):
    """The affine (first-order Taylor model) enclosure of a box contains ln‖Θ_3 v‖_d at
    random points of the box, computed two independent ways: the thin 128-bit ball
    recursion and the float certificate kernel (accurate to FLOAT_TOL here)."""
    d, m = model
    fr = ks.Frame(m)
    rng = np.random.default_rng(7)
    checked = 0
    with ab.precision(128):
        for box in _random_boxes(11, 8, [1e-5, 1e-4, 5e-4]):
            res = ks.affine_theta_log(fr, box, 3)
            if res is None:
                continue
            F = res[0]
            pts = [[rng.uniform(*box.d)] + [rng.uniform(a, b) for a, b in box.x]
                   for _ in range(6)]
            V = np.array([[float(u[i, 0].mid()) for i in range(d.n)] for u in
                          (ks.face_vector(fr, box.face, [(t, t) for t in p[1:]]) for p in pts)])
            fl = theta_norms(d, [p[0] for p in pts], V, 3)[2]  # (δ, v): the diagonal
            for i, p in enumerate(pts):
                ref = _point_log(fr, d, box.face, p)
                if ks.is_upper_only(ref):  # reached the origin: only an upper end exists
                    assert ab.upper(ref) <= ab.upper(F) or ks.is_upper_only(F)
                    continue
                assert F.overlaps(ref)
                lf = math.log(fl[i, i])
                assert ab.lower(F) - FLOAT_TOL * 10 <= lf <= ab.upper(F) + FLOAT_TOL * 10
                checked += 1
    assert checked >= 20


def test_centred_linear_part_is_the_gradient(model):
    """The linear part of the centred form of q = ‖Θ_3 v‖_P² (the last step's quantity)
    is its derivative at the box centre: it must agree with central differences of the
    values at thin boxes (step 1e-6: truncation h²|q‴|/6 ≲ 1e-12·1e6, far below the
    tolerance 1e-4·(1 + |L|))."""
    d, m = model
    fr = ks.Frame(m)
    hstep = 1e-6

    def q_at(face, p):
        b = ks.Box(face, (p[0], p[0]), tuple((t, t) for t in p[1:]))
        return float(ks.affine_theta_log(fr, b, 3)[2].mid())
    with ab.precision(128):
        for box in _random_boxes(12, 4, [1e-9]):
            res = ks.affine_theta_log(fr, box, 3)
            assert res is not None
            Lq = res[1]
            pc = [0.5 * (a + b) for a, b in [box.d] + list(box.x)]
            for j in range(d.n):
                pp, pm = list(pc), list(pc)
                pp[j] += hstep
                pm[j] -= hstep
                fd = (q_at(box.face, pp) - q_at(box.face, pm)) / (2 * hstep)
                lj = float(Lq[0, j].mid())
                assert abs(lj - fd) <= 1e-4 * (1 + abs(lj)) + float(Lq[0, j].rad())


def test_norm_and_sphere_jets_are_derivatives(model):
    """The derivatives of the two nonlinear steps (the implicit-function derivative of the
    log-norm and the sphere map) against central differences of their own values."""
    d, m = model
    fr = ks.Frame(m)
    rng = np.random.default_rng(13)
    h = 1e-7
    with ab.precision(128):
        for _ in range(3):
            w = rng.standard_normal(d.n)
            x = rng.uniform(-1, 1, d.n)
            for jet, y in ((ks._norm_jet, w), (ks._sphere_jet, x)):
                val, D = jet(fr, ab.mat(y[:, None]))
                for j in range(d.n):
                    e = np.zeros(d.n)
                    e[j] = h
                    vp = ab.mid(jet(fr, ab.mat((y + e)[:, None]))[0])
                    vm = ab.mid(jet(fr, ab.mat((y - e)[:, None]))[0])
                    fd = (vp - vm)[:, 0] / (2 * h)
                    col = ab.mid(D)[:, j]
                    assert np.allclose(col, fd, rtol=1e-6, atol=1e-6)


def test_centred_enclosure_decides_where_the_plain_one_cannot(model):
    """On small boxes the centred form's upper end (what decides a proof) is below the
    plain ball recursion's, which wraps (its width does not shrink like the box's)."""
    d, m = model
    fr = ks.Frame(m)
    wins = 0
    with ab.precision(128):
        for box in _random_boxes(14, 6, [1e-4]):
            res = ks.affine_theta_log(fr, box, 3)
            u = ks.face_vector(fr, box.face, [tuple(x) for x in box.x])
            plain = ks.theta_log(fr, box.d[0], box.d[1], u, 3)
            if res is None:
                continue
            if plain is None or ab.upper(plain[-1]) > ab.upper(res[0]):
                wins += 1
    assert wins >= 3


CHAIN2_K2 = """name: chain2-kstar2
A: [[0, 1], [0, 0]]
B: [[0], [1]]
mu: 0.5
rho: 0.3
h: 0.1
simulation:
  x0: [1, -1]
  t_final: 5.0
"""


@pytest.mark.slow
def test_cli_proves_kstar_2_for_an_n2_chain(cli, tmp_path):
    """An n = 2 chain (μ = ½, ρ = 0.3, SDP design) whose grid k* is 2: k = 1 is
    disproven, k = 2 must be proven on all of (0, R] × sphere (small-δ end plus every box
    of the branch and bound proven), exit 0; and the proven bound of ‖Θ_2 v‖_d over the
    boxes must lie above the float kernel's values there (a proof below a sampled value
    would be wrong)."""
    spec = tmp_path / "chain2.yaml"
    spec.write_text(CHAIN2_K2)
    out = tmp_path / "o"
    r = cli("certify", spec, "--verified", "-o", out, "--no-progress", "--time-budget", 900,
            "--max-boxes", 10_000_000)
    c = __import__("json").loads((out / "certificate.json").read_text())
    ksec = c["verified"]["kstar"]
    assert r.exit_code == 0 and c["proven"] is True
    assert ksec["k"] == 2 and ksec["verdict"] == "proven" and ksec["stopped_by"] is None
    bb = ksec["covered"]["branch_and_bound"]
    assert bb["boxes_final"]["open"] == 0 and bb["measure_fraction"]["proven"] == 1.0
    d1, R = bb["delta_range"]
    assert ksec["covered"]["small_delta"]["range"] == [0.0, d1]
    d = design_controller(**load_spec(spec).design_kwargs())
    V = _unit_samples(d, 400, 21)
    th = theta_norms(d, np.linspace(d1, R, 25), V, 2)[1]
    assert th.max() < 1.0 and th.max() <= ksec["worst_upper"]


def test_the_proof_reports_its_k_gt_1_progress(tmp_path):
    """certify --verified's progress callback also hears from the k > 1 branch and bound:
    the boxes decided and open (the CLI shows them in its bar). Bounded by boxes, not by
    time, so a slower machine sees the same messages: the k = 1 cover of this design takes
    about 9,900 boxes, the rest of the budget goes to k = 2, which needs about 800 more
    (so it ends open, stopped by the box budget)."""
    from homdisc_cli.app.certify import run_certify
    from homdisc_cli.verified.app import verified_options

    spec_path = tmp_path / "c.yaml"
    spec_path.write_text(CHAIN2_K2)
    seen = []
    run_certify(load_spec(spec_path), None, progress=lambda d, t, desc=None: seen.append(desc),
                verified=verified_options(time_budget=600.0, max_boxes=10_600))
    k_msgs = [s for s in seen if s and "boxes decided" in s]
    assert k_msgs and all("open" in s for s in k_msgs)
    assert any("of (0, R] settled" in s for s in seen if s)


# ------------------------------------------------------------------ second-order models
def test_second_order_taylor_models_contain_the_function():
    """tm2.TM arithmetic (products, exp, log, x^{−1/2}) over a box: at random points the
    model's value ball contains the function computed independently by mpmath (50
    digits), and the model's range over the box contains it too. The remainder must be of
    third order: halving the box divides it by about 8 (at least 4 here)."""
    import mpmath

    from homdisc_cli.verified import tm2

    mpmath.mp.dps = 50
    rng = np.random.default_rng(31)

    def build(c, h):
        x = tm2.TM.var(arb(c[0]), arb(h), 0, 3)
        y = tm2.TM.var(arb(c[1]), arb(h), 1, 3)
        z = tm2.TM.var(arb(c[2]), arb(h), 2, 3)
        f = (x * y - z).exp() + (x * x + y * z.exp() + 2).log() * (z * z + x + 3).rsqrt()
        return f

    def ref(p):
        x, y, z = (mpmath.mpf(float(v)) for v in p)
        return (mpmath.exp(x * y - z) + mpmath.log(x * x + y * mpmath.exp(z) + 2)
                / mpmath.sqrt(z * z + x + 3))
    with ab.precision(128):
        for _ in range(5):
            c = rng.uniform(-0.8, 0.8, 3)
            rads = []
            for h in (0.1, 0.05):
                f = build(c, h)
                rads.append(ab.upper(abs(f.r)))
                for _ in range(10):
                    tau = rng.uniform(-1, 1, 3)
                    p = c + h * tau
                    val = f.eval([arb(float(t)) for t in tau])
                    r = ref(p)
                    # |float p − exact c + hτ| ≤ 1e-16: the value moves by ≲ 1e-15
                    lo, hi = ab.lower(val) - 1e-14, ab.upper(val) + 1e-14
                    assert lo <= float(r) <= hi
                    rng_ = f.range()
                    assert ab.lower(rng_) - 1e-14 <= float(r) <= ab.upper(rng_) + 1e-14
            assert rads[1] <= rads[0] / 4


def test_noise_terms_keep_the_enclosure_and_its_cancellations():
    """tm2.absorb turns remainders into noise terms: models computed on from absorbed ones
    still contain the function at random points (mpmath, 50 digits; the noise terms
    count over their whole range there), an absorbed error cancels in a difference where
    the interval remainder does not, and a noise index is never reused."""
    import mpmath

    from homdisc_cli.verified import tm2

    mpmath.mp.dps = 50
    rng = np.random.default_rng(37)
    with ab.precision(128):
        for _ in range(5):
            c = rng.uniform(-0.8, 0.8, 3)
            h = 0.08
            x, y, z = (tm2.TM.var(arb(c[j]), arb(h), j, 3) for j in range(3))
            f = (x * y - z).exp() + (x * x + 2).log()
            (fa,), nxt = tm2.absorb([f], 0)
            assert nxt == 1 and fa.r == 0 and len(fa.e) == 1
            g = (fa * fa + x + 1).rsqrt() + fa.exp() * y
            (ga, za), nxt = tm2.absorb([g, z * fa], nxt)
            out = tm2.matvec(arb_mat([[1, -2], [0.5, 3]]), [ga, za])
            for _ in range(10):
                tau = rng.uniform(-1, 1, 3)
                p_ = [mpmath.mpf(float(v)) for v in c + h * tau]
                fv = mpmath.exp(p_[0] * p_[1] - p_[2]) + mpmath.log(p_[0] ** 2 + 2)
                gv = 1 / mpmath.sqrt(fv * fv + p_[0] + 1) + mpmath.exp(fv) * p_[1]
                zv = p_[2] * fv
                refs = [gv - 2 * zv, gv / 2 + 3 * zv]
                for mdl, r in zip(out, refs, strict=True):
                    val = mdl.eval([arb(float(t)) for t in tau])
                    # 1e-14: float(r) rounds the 50-digit value, error ≤ eps·|r| < 1e-15
                    # for these |r| < 5 (a margin of ten)
                    assert ab.lower(val) - 1e-14 <= float(r) <= ab.upper(val) + 1e-14
                    rg = mdl.range()
                    assert ab.lower(rg) - 1e-14 <= float(r) <= ab.upper(rg) + 1e-14
            # f − f: the interval remainder doubles; the absorbed error cancels
            assert float((fa - fa).range().rad()) < float((f - f).range().rad()) / 100
            with pytest.raises(ValueError):
                tm2.absorb([fa], 0)


def test_flow_term_split_and_the_settled_step(model):
    """The identities the second-order box enclosure uses for μ < 0: E = E_0 + L_hQ
    (E_0 = taylor_E(with_Q=False), the flow term from _LQ_range) against the direct form;
    E = E_0 for δ ≥ 1; and the settled step d(l)(I + E(δe^{μl}))d(−l) = I + E_0(δ) where
    δe^{μl} ≥ 1 (by homogeneity it does not depend on l)."""
    d, m = model
    with ab.precision(128):
        for x in (0.3, 0.97, 1.2):
            E0 = ks.taylor_E(m, arb(x), 3, with_Q=False)[0]
            Ed = m.E_direct(x, x)
            if m.mu_f < 0 and x >= 1:
                assert np.all(np.abs(ab.mid(E0) - ab.mid(Ed)) <= ab.rad(Ed) + ab.rad(E0) + 1e-25)
                continue
            LQ = ks._LQ_range(m, arb(x))
            tot = E0 + LQ
            assert np.all(np.abs(ab.mid(tot) - ab.mid(Ed)) <= ab.rad(Ed) + ab.rad(tot) + 1e-25)
        if m.mu_f < 0:
            delta = 0.7
            E0 = ks.taylor_E(m, arb(delta), 3, with_Q=False)[0]
            for lr in (-2.0, -5.0):  # ln r: δe^{μ ln r} = 0.7e^{|μ|·|ln r|} ≥ 1
                dp = delta * math.exp(float(m.mu_f) * lr)
                assert dp >= 1
                M = m.dil(arb(lr)) * (m.I + m.E_direct(dp, dp)) * m.dil(arb(-lr))
                ref = m.I + E0
                # dp is δe^{μl} rounded to a double (relative 2e-16); |dE/dδ| ≲ 1e2 here,
                # so the two sides differ by ≲ 1e-13
                assert np.allclose(ab.mid(M), ab.mid(ref), rtol=0, atol=1e-12)


def test_second_order_box_enclosure_contains_point_trajectories(model):
    """The second-order (Taylor-model) enclosure of a box contains ln‖Θ_3 v‖_d at random
    points of the box (thin 128-bit ball recursion and the float kernel), for boxes as
    wide as the prover uses (up to 3e-2), including δ near and above 1 (μ < 0: the flow
    term split and the settled steps)."""
    d, m = model
    fr = ks.Frame(m)
    rng = np.random.default_rng(17)
    checked = 0
    boxes = list(_random_boxes(19, 10, [1e-3, 1e-2, 3e-2]))
    boxes += [ks.Box(f, (dc - 5e-3, dc + 5e-3), ((0.1, 0.12), (-0.3, -0.28)))
              for dc in (0.98, 1.3, 1.43) for f in (0, 3)]
    with ab.precision(128):
        for box in boxes:
            res = ks.tm_theta_log(fr, box, 3)
            if res is None:
                continue
            F = res[0]
            pts = [[rng.uniform(*box.d)] + [rng.uniform(a, b) for a, b in box.x]
                   for _ in range(5)]
            V = np.array([[float(u[i, 0].mid()) for i in range(d.n)] for u in
                          (ks.face_vector(fr, box.face, [(t, t) for t in p[1:]]) for p in pts)])
            fl = theta_norms(d, [p[0] for p in pts], V, 3)[2]
            for i, p in enumerate(pts):
                ref = _point_log(fr, d, box.face, p)
                if ks.is_upper_only(ref):
                    assert ab.upper(ref) <= ab.upper(F) or ks.is_upper_only(F) or (
                        ab.upper(ref) < -10)
                    continue
                if ks.is_upper_only(F):
                    assert ab.upper(ref) <= ab.upper(F)
                else:
                    assert F.overlaps(ref)
                if fl[i, i] > 0:
                    lf = math.log(fl[i, i])
                    assert lf <= ab.upper(F) + FLOAT_TOL * 10
                    if not ks.is_upper_only(F):
                        assert ab.lower(F) - FLOAT_TOL * 10 <= lf
                checked += 1
    assert checked >= 30


# ------------------------------------------------------------------ mid-trajectory settling
@pytest.fixture(scope="module")
def settle_thresholds(model, small_delta):
    """δ₁(m) for m = 1, 2 from k = 1 proven on (0, δ₀] (the ``small_delta`` fixture)."""
    d, m = model
    d0, c = small_delta
    with ab.precision(128):
        return d0, {j: ks.small_delta_end(m, d0, j, c) for j in (1, 2)}


def test_a_box_settled_mid_trajectory_bounds_its_points(model, settle_thresholds):
    """The small-δ argument applied after a step (a state with ln r_i < 0 and effective δ
    at most δ₁(m) for its m remaining steps decreases in each of them): boxes just above
    the small-δ part that are proven by the argument and not by the enclosure without it
    must bound ln‖Θ_3 v‖_d from above at random points of the
    box (thin ball recursion and float kernel); and the argument must decide some."""
    d, m = model
    d0, thr = settle_thresholds
    # the one-step ratio table off in both frames: it decides these boxes too, and the
    # test is of the small-δ argument alone
    plain = ks.Frame(m)
    plain.use_ratio_table = False
    rng = np.random.default_rng(23)
    with ab.precision(128):
        d1 = ks.small_delta_end(m, d0, 3, ks.one_step_ratio_lower(m, d0)
                                if m.mu_f < 0 else None)
        fr = ks.Frame(m)
        fr.settle = thr
        fr.use_ratio_table = False
        # boxes of the sizes a search reaches first here: 4e-3 to 5e-3 in δ from δ₁ up,
        # an eighth to a half of a face's side
        wd, ga, gb = (4.1e-3, 0.25, 0.5) if m.mu_f < 0 else (5e-3, 0.5, 0.125)
        by_argument = []
        for j in range(2):
            for face in (0, 2, 4):
                for a0 in np.arange(-1.0, 1.0, ga):
                    for b0 in np.arange(-1.0, 1.0, gb):
                        box = ks.Box(face, (d1 + j * wd, d1 + (j + 1) * wd),
                                     ((float(a0), float(a0 + ga)),
                                      (float(b0), float(b0 + gb))))
                        b = ks.tm_theta_log(fr, box, 3)
                        if b is None or not (ks.is_upper_only(b[0]) and b[0] < 0):
                            continue
                        a = ks.tm_theta_log(plain, box, 3)
                        if a is None or not a[0] < 0:
                            by_argument.append((box, ab.upper(b[0])))
        assert len(by_argument) >= 2
        for box, U in by_argument[:8]:
            pts = [[rng.uniform(*box.d)] + [rng.uniform(p, q) for p, q in box.x]
                   for _ in range(4)]
            V = np.array([[float(u[i, 0].mid()) for i in range(d.n)] for u in
                          (ks.face_vector(plain, box.face, [(t, t) for t in p[1:]])
                           for p in pts)])
            fl = theta_norms(d, [p[0] for p in pts], V, 3)[2]
            for i, p in enumerate(pts):
                assert ab.upper(_point_log(plain, d, box.face, p)) <= U
                assert math.log(fl[i, i]) <= U + FLOAT_TOL


def test_the_box_search_gives_the_same_result_with_two_workers(tmp_path):
    """The branch and bound takes its boxes in fixed rounds, so two worker processes give
    the same final boxes, statuses, enclosures and counts as one (here on an n = 2 chain
    whose k = 2 boxes are partly proven within the budget)."""
    spec = tmp_path / "chain2.yaml"
    spec.write_text(CHAIN2_K2)
    d = design_controller(**load_spec(spec).design_kwargs())
    runs = []
    with ab.precision(128):
        m = ArbModel(d)
        for w in (1, 2):
            done, splits, roots, ev, stopped, disp = ks.branch_and_bound(
                m, 2, 1.3, 2.1, 400, deadline=float("inf"), workers=w)
            runs.append((ev, stopped, disp is None, len(splits),
                         [(b.key(), st, None if L is None else L.str(radius=True, more=True))
                          for b, st, L in done]))
    assert runs[0] == runs[1]
    assert any(st == ks.PROVEN for _, st, _ in runs[0][4])
    assert any(st == ks.OPEN for _, st, _ in runs[0][4])


def _certainly_le(a, b) -> bool:
    """a ≤ b for certain, a and b arb balls or mpmath numbers (the latter as balls from
    their 40-digit decimal strings, at the working precision; −inf is below everything)."""
    import mpmath

    if not isinstance(a, arb):
        if mpmath.isinf(a):
            return a < 0
        a = arb(mpmath.nstr(a, 40))
    if not isinstance(b, arb):
        if mpmath.isinf(b):
            return b > 0
        b = arb(mpmath.nstr(b, 40))
    return bool(a <= b)


def test_box_enclosures_contain_independent_mpmath_trajectories(model):
    """The enclosures the proof decides boxes with contain ln‖Θ_k(δ, v)v‖_d computed by an
    independent mpmath implementation of the closed loop (tests/mp_reference.py: 40
    digits, none of homdisc's code) at random (δ, v): the second-order Taylor model of
    random boxes as wide as the prover uses (k = 3) and the thin ball recursion at the
    points (every k ≤ 3). Compared in 128-bit ball arithmetic (not through doubles).
    Tolerance: the mpmath value's own error, ≲ κ·10⁻⁴⁰ with the 3-step map's condition
    number κ ≲ 10¹⁰ for these designs, so 10⁻²⁵; the thin balls are ~10⁻³⁴ wide."""
    from mp_reference import MpLoop

    d, m = model
    fr = ks.Frame(m)
    loop = MpLoop(d)
    T = ab.mid(fr.T)
    rng = np.random.default_rng(29)
    boxes = list(_random_boxes(31, 5, [1e-3, 1e-2, 3e-2]))
    boxes += [ks.Box(f, (dc - 5e-3, dc + 5e-3), ((0.3, 0.32), (-0.5, -0.48)))
              for dc, f in ((1.3, 2), (1.43, 4), (1.9, 0))]
    decided = 0
    with ab.precision(128):
        tol = arb(1e-25)
        for box in boxes:
            res = ks.tm_theta_log(fr, box, 3)
            F = None if res is None else res[0]
            for _ in range(3):
                p = [float(rng.uniform(*box.d))] + [float(rng.uniform(a, b)) for a, b in box.x]
                ref = loop.theta_logs(p[0], loop.face_point(T, box.face, p[1:]), 3)
                thin = ks.theta_log(fr, p[0], p[0], ks.face_vector(fr, box.face,
                                                                   [(t, t) for t in p[1:]]), 3)
                assert thin is not None
                for k, L in enumerate(thin):
                    assert _certainly_le(ref[k], L.upper() + tol), (box, p, k)
                    if not ks.is_upper_only(L):
                        assert _certainly_le(L.lower() - tol, ref[k]), (box, p, k)
                if F is not None:
                    assert _certainly_le(ref[2], F.upper() + tol), (box, p)
                    if not ks.is_upper_only(F):
                        assert _certainly_le(F.lower() - tol, ref[2]), (box, p)
            decided += F is not None
    assert decided >= 4  # the Taylor model encloses most of these boxes (not vacuous)


def test_the_one_step_ratio_bound_bisects_where_a_piece_is_too_wide(monkeypatch):
    """sdp_chain4_ft (n = 4, μ = −½): D(δ') varies fast, so on the 64 fixed pieces of
    (0, δ₀] its balls are too wide for MᵀPM ⪰ c²P (no c without bisection); with the
    bisection a c is proven, and it bounds sampled one-step ratios ‖Θ_1(δ, v)v‖_d from
    below (float kernel, 200 random v, 12 δ)."""
    d = _design("sdp_chain4_ft")
    with ab.precision(128):
        m = ArbModel(d)
        cov = prove_k1(m, 0.3, time_budget=600, max_boxes=20000)
        pr = cov.covered("proven")
        assert pr and pr[0][0] == 0.0
        d0 = pr[0][1]
        monkeypatch.setattr(ks, "RATIO_SPLIT_DEPTH", 0)
        assert ks.one_step_ratio_lower(m, d0) is None
        monkeypatch.undo()
        c = ks.one_step_ratio_lower(m, d0)
    assert c is not None and 0 < c < 1
    V = _unit_samples(d, 200, 9)
    ratio = theta_norms(d, np.linspace(d0 / 50, d0, 12), V, 1)[0]
    assert ratio.min() >= c


def test_the_model_of_E_takes_the_higher_order_where_the_lagrange_term_wraps():
    """paper_si_ft at the second step of a hard box (δ' ∈ about [0.815, 0.844], a Taylor
    model of the box variables): the Lagrange term of order 8 (its coefficient over the
    whole range wraps) is the larger part of the remainder, so the model of E takes
    order 24, whose remainder must be at least ten times smaller; either model must
    contain T⁻¹E(δ')T from the direct form (a different formula) at points of the
    range. Where the range is narrow the truncation terms dominate and order 8 stays."""
    from homdisc_cli.verified import tm2

    d = _design("paper_si_ft")
    with ab.precision(128):
        m = ArbModel(d)
        fr = ks.Frame(m)
        for c, h, wide in ((0.8296, 0.0145, True), (0.8296, 1e-5, False)):
            dl = tm2.TM.var(arb(c), arb(h), 0, 3) + tm2.TM.var(arb(0), arb(h / 3), 1, 3)
            E8 = ks._tm_E(fr, dl, N=8)
            Ea = ks._tm_E(fr, dl)
            r8, ra = ks._max_abs(E8[4]), ks._max_abs(Ea[4])
            if wide:
                assert ra <= r8 / 10
            else:
                assert ra == r8
            for Et in (E8, Ea):
                C0, C1, C2, t, R = Et
                for tau in (-1.0, -0.3, 0.55, 1.0):
                    x = c + h * tau + (h / 3) * 0.2
                    tt = t.eval([arb(tau), arb(0.2), arb(0)])
                    val = C0 + C1 * tt + C2 * tt * tt + R
                    ref = fr.Tinv * m.E_direct(x, x) * fr.T
                    lo, hi = ab.mid(val) - ab.rad(val), ab.mid(val) + ab.rad(val)
                    rm, rr = ab.mid(ref), ab.rad(ref)
                    # x is c + hτ + h/15 rounded to a double: E moves by |E'|·1e-16 ≲ 1e-13
                    assert np.all(lo - 1e-12 <= rm + rr) and np.all(rm - rr <= hi + 1e-12)


def test_the_cached_coefficients_of_E_give_the_same_model_as_fresh_ones():
    """The Taylor coefficients of E are taken at grid points and over grid cells and kept
    in ``Frame.coef_cache`` for boxes whose δ'-ranges are alike: a model built with a
    cache warmed by neighbouring ranges must equal, ball for ball, the one built by a
    fresh frame (the verdict may not depend on the order of the boxes or the worker that
    evaluates them), and the expansion point must lie in the δ'-range."""
    from homdisc_cli.verified import tm2

    d = _design("paper_si_ft")
    with ab.precision(128):
        m = ArbModel(d)
        warm = ks.Frame(m)
        for c in (0.8290, 0.8301, 0.8296, 0.83):
            ks._tm_E(warm, tm2.TM.var(arb(c), arb(0.0145), 0, 3))
        assert warm.coef_cache
        for c, h in ((0.8296, 0.0145), (0.8297, 0.01), (0.4, 1e-3)):
            dl = tm2.TM.var(arb(c), arb(h), 0, 3)
            a, b = ks._tm_E(warm, dl), ks._tm_E(ks.Frame(m), dl)
            for x, y in zip(a[:3] + (a[4],), b[:3] + (b[4],), strict=True):
                assert np.array_equal(ab.mid(x), ab.mid(y)) and np.array_equal(ab.rad(x),
                                                                                 ab.rad(y))
            assert a[3].c.mid() == b[3].c.mid()
            centre = float(dl.c.mid()) - float(a[3].c.mid())  # the expansion point
            assert c - h <= centre <= c + h


def test_a_four_way_split_is_two_recorded_bisections_that_tile_the_box():
    """A box whose first state is too spread is split in four at once: the children must
    be the four exact quarters along the two dimensions, every bisection recorded, so
    that the replay of the bookkeeping (check_boxes) accepts the leaves and the volume is
    kept; a dimension too narrow to split falls back to the widest one, and a box too
    small along every dimension is not split."""
    n, d1, R = 3, 0.2, 0.4
    roots = ks._initial_boxes(n, d1, R, 2)
    splits: list = []
    box = roots[0]
    kids = ks._split(box, (1, 2), R - d1, ks.MIN_WIDTH, splits)
    assert len(kids) == 4 and len(splits) == 3
    assert sorted(k.x for k in kids) == sorted(
        ((a, b), (c, e)) for a, b in ((-1.0, 0.0), (0.0, 1.0)) for c, e in ((-1.0, 0.0),
                                                                             (0.0, 1.0)))
    assert all(k.d == box.d for k in kids)
    assert sum(k.volume() for k in kids) == box.volume()
    final = kids + roots[1:]
    ks.check_boxes(roots, splits, final, n, d1, R)
    with pytest.raises(HomdiscError):
        ks.check_boxes(roots, splits[:-1], final, n, d1, R)  # a bisection not recorded
    tiny = ks.Box(0, (0.3, 0.3 + 1e-12), ((0.1, 0.1 + 1e-12), (0.2, 0.2 + 1e-12)))
    assert ks._split(tiny, (1, 2), R - d1, ks.MIN_WIDTH, []) is None
    # δ too narrow for the preferred dimension: the widest face coordinate instead
    thin = ks.Box(0, (0.3, 0.3 + 1e-12), ((0.0, 1.0), (0.0, 0.5)))
    s2: list = []
    two = ks._split(thin, 0, R - d1, ks.MIN_WIDTH, s2)
    assert [k.x[0] for k in two] == [(0.0, 0.5), (0.5, 1.0)] and s2[0][1] == 1


def test_where_the_last_log_norm_fails_the_bound_from_the_p_norm_contains_the_points():
    """paper_si_ft, a box of face 0 where the last step's state is too spread for its
    log-norm: ln‖Θ_3 v‖_d = ln r_2 + ln‖w_3‖_d is then bounded with ‖w_3‖_P (no dilation
    of w_3). The enclosure must come from that path (the failing state's weights are
    kept), must prove the box (a margin the sampled values show) and must contain
    ln‖Θ_3 v‖_d at points of the box from the thin ball recursion and the float kernel."""
    d = _design("paper_si_ft")
    rng = np.random.default_rng(5)
    with ab.precision(128):
        m = ArbModel(d)
        fr = ks.Frame(m)
        # the ratio table off: it proves this box after the second step already, and the
        # test is of the last step's path
        fr.use_ratio_table = False
        box = ks.Box(0, (0.62, 0.623), ((0.2, 0.23), (-0.3, -0.27)))
        F, _ = ks.tm_theta_log(fr, box, 3)
        assert fr.fail_weights is not None and fr.fail_step is None
        assert not ks.is_upper_only(F) and ab.upper(F) < 0
        pts = [[rng.uniform(*box.d)] + [rng.uniform(a, b) for a, b in box.x] for _ in range(6)]
        V = np.array([[float(u[i, 0].mid()) for i in range(d.n)] for u in
                      (ks.face_vector(fr, 0, [(t, t) for t in p[1:]]) for p in pts)])
        fl = theta_norms(d, [p[0] for p in pts], V, 3)[2]
        for i, p in enumerate(pts):
            ref = _point_log(fr, d, 0, p)
            assert F.overlaps(ref) and ab.upper(ref) <= ab.upper(F)
            lf = math.log(fl[i, i])
            assert ab.lower(F) - FLOAT_TOL <= lf <= ab.upper(F) + FLOAT_TOL
