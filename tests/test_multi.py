"""Multi-input plants (Assumption 2, cor:cascade, cor:con_full_MIMO, cor:con_reduced_MIMO).

The paper's cascade example (configs/paper_cascade.yaml): the printed settling times are
not reproducible (SPEC §12.6); what is tested is what the corollaries guarantee: under the
consistent and the full schemes both blocks reach ‖x_i‖ ≤ 1e−9 in finite time, block 2
first, and stay there; the explicit scheme does not settle.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from conftest import CONFIGS, X_FT, Y_FT
from scipy.integrate import solve_ivp

from homdisc_cli.certificate.multi import certify_blocks, mimo_certificate
from homdisc_cli.core.control import continuous_control
from homdisc_cli.core.flow import Flow
from homdisc_cli.errors import DesignError, HomdiscError, SpecError
from homdisc_cli.schemes.multi import make_multi_scheme
from homdisc_cli.schemes.sampling import Sampler
from homdisc_cli.simulation.simulate import block_metrics, simulate
from homdisc_cli.spec.config import load_spec, parse_spec
from homdisc_cli.synthesis.design import remark_XY
from homdisc_cli.synthesis.multi import (
    MULTI_SCHEMES,
    block_form_hint,
    check_assumption2,
    design_blocks,
    find_block_form,
    same_sign,
)

TOL = 1e-9
X1 = X_FT
Y1 = Y_FT
X2 = [[1.0, -4.0], [-4.0, 63.0]]
Y2 = [[-39.0, -126.0]]


def cascade_AB():
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = A[3, 4] = 1.0
    A[0, 3] = 1.0  # A12 = [[1, 0], [0, 0], [0, 0]]
    B = np.zeros((5, 2))
    B[2, 0] = B[4, 1] = 1.0
    return A, B


X0 = np.array([1.0, -1.0, 0.0, 1.0, 0.0])


@pytest.fixture(scope="module")
def paper():
    spec = load_spec(CONFIGS / "paper_cascade.yaml")
    return spec, design_blocks(**spec.multi_design_kwargs())


@pytest.fixture(scope="module")
def paper_runs(paper):
    spec, md = paper
    A, B = cascade_AB()
    return {
        nm: simulate(A, B, spec.h, make_multi_scheme(nm, md, spec.h), X0, 10.0)
        for nm in ("explicit", "full", "consistent", "continuous")
    }


# --------------------------------------------------------------------------- spec / data
def test_paper_config_matches_paper_data(paper):
    spec, md = paper
    A, B = cascade_AB()
    assert spec.is_multi and spec.block_sizes == [3, 2]
    np.testing.assert_array_equal(spec.A_array(), A)
    np.testing.assert_array_equal(spec.B_array(), B)
    np.testing.assert_array_equal(spec.x0_array(), X0)
    assert spec.h == 0.05 and spec.mu_values == [-0.25, -1.0] and spec.rho_values == [1.0, 2.0]
    # block 2 X, Y = the Remark's closed form with x11 = 1 (double-checked against design.py)
    Xr, Yr = remark_XY(-1.0, 2.0)
    np.testing.assert_allclose(Xr, X2)
    np.testing.assert_allclose(Yr, Y2)
    d1, d2 = md.designs
    np.testing.assert_allclose(d1.Gd, np.diag([1.5, 1.25, 1.0]), atol=1e-12)
    np.testing.assert_allclose(d2.Gd, np.diag([2.0, 1.0]), atol=1e-12)
    assert d1.source == d2.source == "given"
    assert d1.lmi_residual_given < 1e-4 and d2.lmi_residual_given < 1e-14
    np.testing.assert_allclose(md.coupling(0, 1), [[1, 0], [0, 0], [0, 0]])


def test_gains_dict_has_blocks(paper):
    _, md = paper
    g = md.to_dict()
    json.dumps(g, allow_nan=False)
    assert [b["index"] for b in g["blocks"]] == [1, 2]
    assert [b["size"] for b in g["blocks"]] == [3, 2]
    assert [b["offset"] for b in g["blocks"]] == [0, 3]
    for b, mu in zip(g["blocks"], [-0.25, -1.0], strict=True):
        assert b["mu"] == mu
        for key in ("G0", "Gd", "K0", "K", "P", "X", "Y", "alpha", "beta", "lmi_residual"):
            assert key in b
    assert g["mu"] == [-0.25, -1.0] and g["block_sizes"] == [3, 2]


# --------------------------------------------------------------------------- Assumption 2
def test_check_assumption2_returns_blocks():
    A, B = cascade_AB()
    (A1, B1), (A2, B2) = check_assumption2(A, B, [3, 2])
    np.testing.assert_array_equal(A1, np.diag([1.0, 1.0], 1))
    np.testing.assert_array_equal(B2, [[0.0], [1.0]])


def _raises(exc, fn, *parts):
    with pytest.raises(exc) as ei:
        fn()
    for p in parts:
        assert p in str(ei.value), str(ei.value)
    return str(ei.value)


def test_check_assumption2_errors_name_the_block():
    A, B = cascade_AB()
    A_low = A.copy()
    A_low[3, 1] = 2.0  # below diagonal block 1
    _raises(SpecError, lambda: check_assumption2(A_low, B, [3, 2]),
            "block upper triangular", "diagonal block 1")
    B_bad = B.copy()
    B_bad[0, 1] = 1.0  # input 2 acts on block 1
    _raises(SpecError, lambda: check_assumption2(A, B_bad, [3, 2]),
            "B: must be block diagonal", "column 2", "block 2")
    A_nn = A.copy()
    A_nn[4, 3] = 1.0  # A_2 = [[0, 1], [1, 0]]: not nilpotent
    _raises(DesignError, lambda: check_assumption2(A_nn, B, [3, 2]), "block 2", "nilpotent")
    A_unc = A.copy()
    A_unc[1, 2] = 0.0  # block 1 chain broken
    _raises(DesignError, lambda: check_assumption2(A_unc, B, [3, 2]),
            "block 1", "not controllable")
    _raises(SpecError, lambda: check_assumption2(A, B, [3, 3]), "sum to 6")
    _raises(SpecError, lambda: check_assumption2(A, B, [2, 2, 1]), "3 blocks", "m = 2")


def test_design_errors_name_the_block():
    A, B = cascade_AB()
    _raises(DesignError, lambda: design_blocks(A, B, [3, 2], [-0.25, 0.75], [1, 2]),
            "block 2:", "mu")
    _raises(DesignError, lambda: design_blocks(A, B, [3, 2], [-0.25, -1.0], [1, 2],
                                               overrides=[None, ([[1, 0], [0, 1]], [[1, 1]])]),
            "block 2:")
    _raises(DesignError, lambda: design_blocks(A, B, [3, 2], [-0.25, -1, -1], [1, 2]), "mu")


# --------------------------------------------------------------------------- schemes
def test_each_input_uses_only_its_own_block(paper):
    spec, md = paper
    h = spec.h
    S = [Sampler(d, h) for d in md.designs]
    cons = make_multi_scheme("consistent", md, h)
    expl = make_multi_scheme("explicit", md, h)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.normal(size=5)
        u = cons.control(x)
        assert u.shape == (2,)
        np.testing.assert_allclose(u[0], S[0].consistent_u(x[None, :3])[0], rtol=1e-12)
        np.testing.assert_allclose(u[1], S[1].consistent_u(x[None, 3:])[0], rtol=1e-12)
        y = x.copy()
        y[3:] = rng.normal(size=2)  # change block 2 only: u_1 is unchanged
        assert cons.control(y)[0] == u[0]
        assert expl.control(y)[0] == expl.control(x)[0]
        np.testing.assert_allclose(expl.control(x)[1], continuous_control(md.designs[1], x[3:])[0])
    # batch = per-sample control for stateless schemes
    Xs = rng.normal(size=(4, 5))
    np.testing.assert_allclose(cons.batch(Xs), np.array([cons.control(x) for x in Xs]))


def test_full_scheme_is_exact_for_the_autonomous_last_block(paper, paper_runs):
    """cor:con_full_MIMO: block 2 is undriven, so at t = k n_2 h it equals the continuous
    closed loop (Theorem thm:con_full); block 2 inputs come in packets of n_2 = 2."""
    spec, md = paper
    res = paper_runs["full"]
    fl = Flow(md.designs[1])
    for k in range(1, 6):
        t = 2 * k * spec.h
        np.testing.assert_allclose(res.x[2 * k, 3:], fl.advance(t, X0[3:]), atol=1e-10)


def test_paper_cascade_finite_time_block2_first(paper_runs):
    for nm in ("consistent", "full", "continuous"):
        res = paper_runs[nm]
        assert not res.diverged
        b1, b2 = block_metrics(res.t, res.x, [3, 2], TOL)
        assert b1["settling_time"] is not None and b2["settling_time"] is not None, nm
        assert b2["settling_time"] < b1["settling_time"], nm
        # and they stay: every later sample is within the tolerance (exact zero in fact)
        assert np.all(np.linalg.norm(res.x[res.t >= b1["settling_time"]], axis=1) <= TOL)
        assert res.metrics["settling_time"] == b1["settling_time"]
        assert b1["settling_time"] < 6.0
    # explicit: chatters (mu2 = -1), neither block settles
    res = paper_runs["explicit"]
    b1, b2 = block_metrics(res.t, res.x, [3, 2], TOL)
    assert b1["settling_time"] is None and b2["settling_time"] is None
    assert res.metrics["residual_amplitude"] > 1e-2


def test_continuous_reference_block2_settling_time(paper, paper_runs):
    """Block 2 is autonomous: T_2 = ‖x_2(0)‖_d^{−μ_2}/(−μ_2 ρ_2) (eq:LF)."""
    _, md = paper
    d2 = md.designs[1]
    T2 = d2.dil.norm(X0[3:]) / (1.0 * 2.0)
    b2 = block_metrics(paper_runs["continuous"].t, paper_runs["continuous"].x, [3, 2])[1]
    assert b2["settling_time"] == pytest.approx(np.ceil(T2 / 0.05) * 0.05)


def test_continuous_reference_matches_direct_integration(paper):
    """While block 2 is nonzero the coupled loop is integrated; compare with solve_ivp of
    the whole closed loop (both blocks) over [0, 0.4] (before T_2 ≈ 0.54)."""
    _, md = paper
    A, B = cascade_AB()
    sc = make_multi_scheme("continuous", md, 0.05)

    def rhs(t, x):
        return A @ x + B @ sc.continuous(x)

    sol = solve_ivp(rhs, (0, 0.4), X0, method="DOP853", rtol=1e-11, atol=1e-13)
    x = X0.copy()
    for _ in range(8):
        x = sc.advance(0.05, x)
    np.testing.assert_allclose(x, sol.y[:, -1], rtol=1e-7, atol=1e-9)
    assert sc.ode_steps == 8


def test_block_metrics():
    t = np.arange(5) * 0.1
    X = np.array([[1, 1], [1, 0], [1e-12, 0], [0, 0], [0, 0]], dtype=float)
    b1, b2 = block_metrics(t, X, [1, 1])
    assert b1["settling_time"] == pytest.approx(0.2) and b2["settling_time"] == pytest.approx(0.1)
    X[-1, 0] = 1.0
    assert block_metrics(t, X, [1, 1])[0]["settling_time"] is None


# --------------------------------------------------------------------------- certificates
def test_certificate_per_block(paper):
    _, md = paper
    certs = certify_blocks(md, delta_points=40, sphere_points=200, k_max=5)
    assert len(certs) == 2 and all(c.holds for c in certs)
    assert certs[1].r_star == pytest.approx(1.0)  # Remark: r* = 1
    assert certs[1].kstar == 1
    summ = mimo_certificate(md, certs)
    json.dumps(summ, allow_nan=False)
    assert summ["holds"] and summ["same_sign"]
    assert [b["index"] for b in summ["blocks"]] == [1, 2]
    assert "Corollary 4" in summ["verdict"]


def test_mimo_verdict_needs_same_sign():
    assert same_sign([-0.25, -1]) and same_sign([0.2, 0.5])
    assert not same_sign([-0.25, 0.5])
    A, B = cascade_AB()
    md = design_blocks(A, B, [3, 2], [-0.25, 0.5], [1.0, 2.0], overrides=[(X1, Y1), None])

    class _C:
        holds = True

        def to_dict(self):
            return {}

    summ = mimo_certificate(md, [_C(), _C()])
    assert not summ["holds"] and "does not apply" in summ["verdict"]


# --------------------------------------------------------------------------- other coords
def _random_T(seed=3):
    return np.random.default_rng(seed).normal(size=(5, 5))


def test_find_block_form_identity_on_block_form():
    A, B = cascade_AB()
    bf = find_block_form(A, B)
    assert bf.identity and bf.blocks == [3, 2]


def test_find_block_form_recovers_rotated_cascade():
    """x = T z with a dense random T: detection returns T' with T'⁻¹AT' = the paper's A."""
    A, B = cascade_AB()
    T = _random_T()
    Ax, Bx = T @ A @ np.linalg.inv(T), T @ B
    with pytest.raises(SpecError):
        check_assumption2(Ax, Bx, [3, 2])
    bf = find_block_form(Ax, Bx)
    assert bf.order == [0, 1] and bf.blocks == [3, 2] and not bf.identity
    np.testing.assert_allclose(bf.Az, A, atol=1e-9)
    np.testing.assert_allclose(bf.Bz, B, atol=1e-12)
    np.testing.assert_allclose(bf.T, T, rtol=1e-9, atol=1e-9)  # the chains are T's columns


def test_auto_block_form_simulates_in_user_coordinates():
    """blocks="auto" (library): inputs swapped and states mixed; the consistent scheme acts
    on the user's x and u, and both blocks (in z = T⁻¹x) still reach 0 in finite time."""
    A, B = cascade_AB()
    T = _random_T(7)
    Ax, Bx = T @ A @ np.linalg.inv(T), (T @ B)[:, ::-1]
    md = design_blocks(Ax, Bx, "auto", [-0.25, -0.5], [1.0, 1.0])
    tf = md.transform
    assert tf is not None
    check_assumption2(tf.Az, tf.Bz, tf.blocks)  # a genuine block form
    np.testing.assert_allclose(tf.Tinv @ Ax @ tf.T, tf.Az, atol=1e-9)
    np.testing.assert_allclose(tf.Tinv @ Bx[:, tf.order], tf.Bz, atol=1e-9)
    x0 = T @ X0
    res = simulate(Ax, Bx, 0.05, make_multi_scheme("consistent", md, 0.05), x0, 15.0)
    bm = block_metrics(res.t, tf.to_z(res.x), tf.blocks)
    assert all(b["settling_time"] is not None for b in bm)
    assert np.linalg.norm(res.x[-1]) <= 1e-9
    assert "transform" in md.to_dict()


def test_refusal_when_no_block_form():
    # 3-chain with inputs e3 and e2 + e3: controllable, nilpotent, but only an input mixing
    # (u2 - u1) would give a block form; not searched -> refused with the reason
    A = np.diag([1.0, 1.0], 1)
    B = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    _raises(SpecError, lambda: find_block_form(A, B), "no block form of Assumption 2")
    _raises(SpecError, lambda: find_block_form(np.eye(2), np.eye(2)), "not nilpotent")
    hint = block_form_hint(A, B, [2, 1])
    assert "transform x = T z yourself" in hint and "no such T found" in hint


def test_refusal_message_tells_what_to_provide():
    A, B = cascade_AB()
    T = np.eye(5)
    T[3, 0] = 1.0  # x4 = z4 + z1
    Ax, Bx = T @ A @ np.linalg.inv(T), T @ B
    msg = _raises(SpecError, lambda: check_assumption2(Ax, Bx, [3, 2]),
                  "block upper triangular", "A := T⁻¹AT", "x0 := T⁻¹x0", "one exists",
                  "blocks [3, 2]", "T = [[1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0], "
                  "[1, 0, 0, 1, 0]")
    assert "\n" not in msg


def _spec_dict(**kw):
    A, B = cascade_AB()
    d = {"name": "c", "A": A.tolist(), "B": B.tolist(), "blocks": [3, 2], "mu": [-0.25, -1.0],
         "rho": [1.0, 2.0], "h": 0.05, "simulation": {"x0": X0.tolist(), "t_final": 8.0}}
    d.update(kw)
    return d


def test_spec_refusal_in_other_coordinates():
    A, B = cascade_AB()
    T = np.eye(5)
    T[3, 0] = 1.0
    Ax = (T @ A @ np.linalg.inv(T)).tolist()
    msg = _raises(SpecError, lambda: parse_spec(_spec_dict(A=Ax)),
                  "A: must be block upper triangular", "one exists", "find_block_form")
    assert "\n" not in msg
    d = _spec_dict(mu=-0.25, rho=1.0)
    d.pop("blocks")
    _raises(SpecError, lambda: parse_spec(d), "blocks: required", "give `blocks: [3, 2]`")


# --------------------------------------------------------------------------- own spec
def test_three_block_fixed_time_spec():
    spec = load_spec(CONFIGS / "multi_three_block_fxt.yaml")
    md = design_blocks(**spec.multi_design_kwargs())
    assert md.blocks == [2, 2, 1] and all(d.source == "sdp" for d in md.designs)
    A, B, h, x0 = spec.A_array(), spec.B_array(), spec.h, spec.x0_array()
    runs = {nm: simulate(A, B, h, make_multi_scheme(nm, md, h), x0, 10.0)
            for nm in ("explicit", "consistent", "full")}
    assert runs["explicit"].diverged
    for nm in ("consistent", "full"):
        r = runs[nm]
        assert not r.diverged
        norms = np.linalg.norm(r.x, axis=1)
        assert norms[-1] < 1e-3 * norms[0]
        # nearly fixed-time: after the first second the state is within a small ball
        assert norms[r.t >= 5.0].max() < 1.0


def test_all_scheme_names():
    assert set(MULTI_SCHEMES) == {"explicit", "full", "consistent", "semi_implicit", "continuous"}
    A, B = cascade_AB()
    md = design_blocks(A, B, [3, 2], [-0.25, -1.0], [1.0, 2.0],
                       overrides=[(X1, Y1), (X2, Y2)])
    with pytest.raises(HomdiscError):
        make_multi_scheme("implicit", md, 0.05)
    with pytest.raises(HomdiscError):
        make_multi_scheme("full", md, 0.05).batch(np.zeros((1, 5)))


# --------------------------------------------------------------------------- CLI
def test_cli_design_and_simulate_paper_cascade(cli, tmp_path):
    out = tmp_path / "d"
    r = cli("design", CONFIGS / "paper_cascade.yaml", "-o", out)
    assert r.exit_code == 0, r.stderr
    g = json.loads((out / "gains.json").read_text())
    assert [b["size"] for b in g["blocks"]] == [3, 2]
    assert yaml.safe_load((out / "gains.yaml").read_text())["blocks"][1]["mu"] == -1.0
    out = tmp_path / "s"
    r = cli("simulate", CONFIGS / "paper_cascade.yaml", "-o", out,
            "--scheme", "explicit", "--scheme", "consistent")
    assert r.exit_code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    cons = s["schemes"]["consistent"]
    b1, b2 = (b["settling_time"] for b in cons["blocks"])
    assert b2 < b1 and cons["settling_time"] == b1
    assert s["schemes"]["explicit"]["settling_time"] is None
    head = (out / "trajectory_consistent.csv").read_text().splitlines()[0]
    assert head == "t,x1,x2,x3,x4,x5,u1,u2"


def test_cli_refuses_other_coordinates(cli, tmp_path, write_spec):
    A, B = cascade_AB()
    T = np.eye(5)
    T[3, 0] = 1.0
    p = write_spec(_spec_dict(A=(T @ A @ np.linalg.inv(T)).tolist()))
    r = cli("design", p, "-o", tmp_path / "o")
    assert r.exit_code == 2
    assert "block form of Assumption 2" in r.stderr and "one exists" in r.stderr
    assert not (tmp_path / "o").exists()


def test_cli_certify_paper_cascade_small_grid(cli, tmp_path, write_spec):
    d = yaml.safe_load((CONFIGS / "paper_cascade.yaml").read_text())
    d["certify"] = {"delta_points": 30, "sphere_points": 100, "k_max": 4}
    out = tmp_path / "c"
    r = cli("certify", write_spec(d), "-o", out)
    assert r.exit_code == 0, r.stderr
    c = json.loads((out / "certificate.json").read_text())
    assert c["multi_input"] and c["holds"]
    assert [b["kstar"]["found"] for b in c["blocks"]] == [3, 1]
    assert (out / "lambda_min_block2.csv").exists()


@pytest.mark.slow
def test_cli_certify_own_spec(cli, tmp_path, write_spec):
    d = yaml.safe_load((CONFIGS / "multi_three_block_fxt.yaml").read_text())
    d["certify"] = {"delta_points": 30, "sphere_points": 100, "k_max": 3}
    out = tmp_path / "c"
    r = cli("certify", write_spec(d), "-o", out)
    assert r.exit_code == 0, r.stderr
    c = json.loads((out / "certificate.json").read_text())
    assert c["multi_input"] and c["holds"] and c["same_sign"]
    assert [b["size"] for b in c["blocks"]] == [2, 2, 1]
    assert all(b["kstar"]["found"] == 1 for b in c["blocks"])
    assert (out / "lambda_min_block3.csv").read_text().startswith("delta,lambda_min\n")


@pytest.mark.slow
def test_cli_certify_paper_cascade_default_grid(cli, tmp_path):
    out = tmp_path / "c"
    r = cli("certify", CONFIGS / "paper_cascade.yaml", "-o", out)
    assert r.exit_code == 0, r.stderr
    c = json.loads((out / "certificate.json").read_text())
    b1, b2 = c["blocks"]
    assert c["holds"]
    assert not b1["k1"]["holds"] and b1["kstar"]["found"] == 3
    assert b2["k1"]["holds"] and b2["kstar"]["found"] == 1
    assert b2["r_star"] == pytest.approx(1.0)


@pytest.mark.slow
def test_cli_simulate_own_spec_all_schemes(cli, tmp_path):
    out = tmp_path / "s"
    r = cli("simulate", CONFIGS / "multi_three_block_fxt.yaml", "-o", out)
    assert r.exit_code == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())["schemes"]
    assert s["explicit"]["diverged"]
    for nm in ("full", "consistent", "semi_implicit", "continuous"):
        assert not s[nm]["diverged"] and s[nm]["final_norm"] < 1.0, nm
        assert len(s[nm]["blocks"]) == 3


def test_one_per_block_controllability_check_for_spec_and_library():
    """The spec loader and check_assumption2 refuse an uncontrollable block pair with the
    same reason (core.blockform.block_controllability_violation)."""
    from homdisc_cli.core.blockform import block_controllability_violation
    from homdisc_cli.errors import DesignError, SpecError
    from homdisc_cli.spec.config import parse_spec

    A = np.zeros((4, 4))
    A[2, 3] = 1.0  # block 2 = a 2-chain driven by u2
    A[0, 2] = 1.0  # block 1 (A_1 = 0, B_1 = e_2) is driven by block 2: the whole pair is
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])  # controllable, block 1 not
    reason = block_controllability_violation(A, B, [2, 2])
    assert reason and reason.startswith("block 1 pair is not controllable")
    with pytest.raises(DesignError) as lib:
        check_assumption2(A, B, [2, 2])
    with pytest.raises(SpecError) as spec:
        parse_spec({"A": A.tolist(), "B": B.tolist(), "blocks": [2, 2], "mu": [-0.5, -0.5],
                    "rho": [1.0, 1.0], "h": 0.1})
    assert reason in str(lib.value) and reason in str(spec.value)
