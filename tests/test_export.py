"""homdisc export: the generated C controller against the Python reference.

Needs a C compiler (``cc``); every test that compiles is skipped with the reason when there
is none. The default run uses 1000 random states per config (+ special states); the slow
test covers every shipped config with the full 1e4 states of ``--verify``.
"""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
from conftest import CONFIGS

from homdisc_cli.errors import DesignError, SpecError
from homdisc_cli.export import generate, plant_tables, run_export
from homdisc_cli.export.codegen import default_prefix
from homdisc_cli.export.verify import (
    CFLAGS,
    TOL_DOUBLE,
    TOL_SINGLE,
    closed_loop,
    compare,
    compile_c,
    find_compiler,
    reference_scheme,
    run_harness,
    verification_states,
    verify_export,
)
from homdisc_cli.spec.config import load_spec

CC = find_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler (cc) on this machine")


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    """Compile the exports once per (config, scheme, precision) for the module."""
    cache = {}

    def get(cfg, scheme="consistent", precision="double"):
        key = (cfg, scheme, precision)
        if key not in cache:
            spec = load_spec(CONFIGS / f"{cfg}.yaml")
            pt = plant_tables(spec, scheme=scheme)
            gen = generate(pt, "ctl", scheme, precision, source=cfg)
            d = tmp_path_factory.mktemp(f"{cfg}_{scheme}_{precision}")
            cache[key] = (spec, pt, gen, compile_c(gen, d, CC))
        return cache[key]

    return get


def _check(built, cfg, scheme="consistent", precision="double", count=1000):
    spec, pt, gen, b = built(cfg, scheme, precision)
    X = verification_states(pt, count=count)
    out = run_harness(b["exe"], X, pt.m)
    ref = reference_scheme(pt, scheme)
    U = np.array([np.asarray(ref.control(x), dtype=float) for x in X])
    return compare(out, U, X), out, X, U


# ----------------------------------------------------------------------- generated text
def test_generated_source_is_dependency_free():
    spec = load_spec(CONFIGS / "paper_cascade.yaml")
    gen = generate(plant_tables(spec), "casc", "consistent", "double")
    c = gen.files["casc.c"]
    assert re.findall(r"#include\s*[<\"]([^>\"]+)", c) == ["math.h", "casc.h"]
    for bad in ("malloc", "calloc", "free(", "printf", "stdlib"):
        assert bad not in c
    # every file-scope static object is const (no global mutable state)
    for line in c.splitlines():
        if line.startswith("static ") and "(" not in line.split("=")[0]:
            assert line.startswith("static const "), line
    h = gen.files["casc.h"]
    assert "int casc_control(const double x[CASC_N], double u[CASC_M]);" in h
    assert "#define CASC_N 5" in h and "#define CASC_M 2" in h
    assert set(gen.files) == {"casc.h", "casc.c", "casc_test.c", "README.md"}


def test_prefix_and_options_are_checked():
    spec = load_spec(CONFIGS / "paper_si_ft.yaml")
    pt = plant_tables(spec)
    for bad in ("1abc", "a-b", "int", ""):
        with pytest.raises(SpecError, match="--prefix"):
            generate(pt, bad)
    with pytest.raises(SpecError, match="--scheme: unknown export scheme 'full'; use one of "
                                        "consistent, explicit"):
        generate(pt, "ok", scheme="full")
    with pytest.raises(SpecError, match="--precision"):
        generate(pt, "ok", precision="half")
    assert default_prefix("paper-si-ft") == "paper_si_ft"
    assert default_prefix("3x") == "homdisc_3x"


# ----------------------------------------------------------------------- compiled
@needs_cc
@pytest.mark.parametrize("scheme", ["consistent", "explicit"])
@pytest.mark.parametrize("precision", ["double", "single"])
def test_compiles_warning_free(tmp_path, scheme, precision):
    spec = load_spec(CONFIGS / "multi_three_block_fxt.yaml")
    gen = generate(plant_tables(spec, scheme=scheme), "ctl", scheme, precision)
    (tmp_path / "ctl.c").write_text(gen.files["ctl.c"])
    (tmp_path / "ctl.h").write_text(gen.files["ctl.h"])
    r = subprocess.run([CC, *CFLAGS, "-c", "ctl.c"], cwd=tmp_path, capture_output=True,
                       text=True)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert "-Werror" in CFLAGS and "-pedantic" in CFLAGS


@needs_cc
@pytest.mark.parametrize("cfg", ["paper_si_ft", "paper_si_fxt", "paper_cascade",
                                 "sdp_nilpotent_rotated"])
def test_consistent_matches_python_reference(built, cfg):
    c, out, X, U = _check(built, cfg)
    assert c["status_mismatch"] == 0
    assert c["compared"] == X.shape[0]
    assert c["max_rel_error"] <= TOL_DOUBLE, c
    # both formulas and (μ < 0) the origin-reached case are exercised
    paths = set(np.unique(out["path"]).tolist())
    assert {1, 2} <= paths
    if "ft" in cfg or "cascade" in cfg or "rotated" in cfg:
        assert 3 in paths
    assert c["max_newton_iters"] <= 10


@needs_cc
def test_explicit_matches_python_reference(built):
    c, out, X, U = _check(built, "paper_si_ft", "explicit")
    assert c["max_rel_error"] <= TOL_DOUBLE, c
    assert set(np.unique(out["path"]).tolist()) <= {0, 5}


@needs_cc
def test_single_precision_bound(built):
    c, *_ = _check(built, "paper_si_ft", "consistent", "single")
    assert c["status_mismatch"] == 0
    assert c["max_rel_error"] <= TOL_SINGLE, c


@needs_cc
def test_zero_nonfinite_and_extremes(built):
    spec, pt, gen, b = built("paper_cascade")
    X = np.array([
        [0, 0, 0, 0, 0],
        [np.nan, 1, 0, 0, 0],
        [0, 0, 0, np.inf, 0],
        [0, 0, -np.inf, 0, 1],
        [1e300, -1e300, 1e300, 1e-300, 0],
        [0, 0, 0, 1, 0],
    ], dtype=float)
    out = run_harness(b["exe"], X, pt.m)
    assert out["status"].tolist() == [0, 1, 1, 1, 0, 0]
    assert np.array_equal(out["u"][0], [0.0, 0.0])
    assert np.all(out["u"][1:4] == 0.0)  # u = 0 on a non-finite input
    assert np.all(np.isfinite(out["u"][4]))
    ref = reference_scheme(pt, "consistent")
    for k in (4, 5):
        np.testing.assert_allclose(out["u"][k], ref.control(X[k]), rtol=TOL_DOUBLE, atol=0)
    assert out["u"][5][0] == 0.0  # block 1 at 0: u_1 = 0 (u_1 depends on x_1 only)


@needs_cc
def test_overflow_status_explicit_fxt(built):
    # explicit scheme, μ > 0: u ~ ‖x‖_d^{1+μ} leaves the double range for huge x
    spec, pt, gen, b = built("paper_si_fxt", "explicit")
    X = np.array([[1e300, 0, 0], [1.0, 2.0, 3.0]])
    out = run_harness(b["exe"], X, pt.m)
    assert out["status"].tolist() == [3, 0]
    assert out["u"][0][0] == 0.0
    with np.errstate(all="ignore"):
        assert not np.isfinite(reference_scheme(pt, "explicit").control(X[0])).all()


@needs_cc
@pytest.mark.parametrize("cfg", ["paper_si_ft", "paper_si_fxt"])
def test_closed_loop_reproduces_simulate(built, cfg):
    spec, pt, gen, b = built(cfg)
    cl = closed_loop(spec, pt, b["lib"], "ctl", "consistent")
    assert cl["same"] and cl["nonzero_status"] == 0
    assert cl["max_state_deviation"] <= 1e-12
    if cfg == "paper_si_ft":  # the paper: x = 0 for t >= 4.65
        assert cl["settling_time_c"] == pytest.approx(4.65)
    else:  # nearly fixed time from [110, -110, 0]: bounded, converging, not diverged
        assert not cl["diverged_c"]


@needs_cc
def test_run_export_writes_files_and_verify(tmp_path):
    spec = load_spec(CONFIGS / "paper_remark_n2.yaml")
    out = tmp_path / "c"
    summary, code = run_export(spec, out, prefix="rem", verify=True, states=500, timing=False)
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(
        [".homdisc-manifest.json", "rem.h", "rem.c", "rem_test.c", "README.md", "verify.json"])
    v = summary["verify"]
    assert v["passed"] and v["comparison"]["max_rel_error"] <= TOL_DOUBLE
    assert "max relative error" in (out / "README.md").read_text()
    # the harness builds from the written files alone (README's command)
    r = subprocess.run([CC, "-std=c99", "-O2", "rem.c", "rem_test.c", "-o", "t", "-lm"],
                       cwd=out, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["./t"], cwd=out, input="1 0\n0 0\n", capture_output=True, text=True)
    rows = [line.split() for line in r.stdout.splitlines()]
    assert rows[1][:2] == ["0", "0"]


def test_run_export_bad_prefix_writes_nothing(tmp_path):
    spec = load_spec(CONFIGS / "paper_si_ft.yaml")
    with pytest.raises(SpecError):
        run_export(spec, tmp_path / "c", prefix="9bad")
    assert not (tmp_path / "c").exists()


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("cfg", sorted(p.stem for p in CONFIGS.glob("*.yaml")))
def test_verify_every_shipped_config(cfg):
    spec = load_spec(CONFIGS / f"{cfg}.yaml")
    if spec.is_multi and spec.auto_blocks:
        # blocks: auto (a plant not in block form) is refused by export, with a reason
        with pytest.raises(DesignError, match="block form"):
            plant_tables(spec)
        return
    pt = plant_tables(spec)
    rep = verify_export(generate(pt, "ctl"), pt, spec, timing=False)
    assert rep.passed, rep.to_dict()


# ----------------------------------------------------------------------- CLI
def test_cli_export_writes_files(cli, tmp_path):
    out = tmp_path / "c"
    r = cli("export", str(CONFIGS / "paper_si_fxt.yaml"), "-o", str(out), "--prefix", "fxt",
            "--precision", "single")
    assert r.exit_code == 0, r.output
    assert "int fxt_control(const double x[3], double u[1])" in r.output
    assert sorted(p.name for p in out.iterdir()) == [".homdisc-manifest.json", "README.md",
                                                     "fxt.c", "fxt.h", "fxt_test.c"]
    assert "typedef float fxt_i_real;" in (out / "fxt.c").read_text()  # internal: NAME_i_*


@pytest.mark.parametrize("args, text", [
    (["--prefix", "9x"], "error: --prefix"),
    (["--scheme", "full"],
     "error: --scheme: unknown export scheme 'full'; use one of consistent, explicit"),
    (["--precision", "quad"], "error: --precision"),
])
def test_cli_export_bad_options_exit_2(cli, tmp_path, args, text):
    out = tmp_path / "c"
    r = cli("export", str(CONFIGS / "paper_si_ft.yaml"), "-o", str(out), *args)
    assert r.exit_code == 2
    assert text in r.output
    assert not out.exists()


# ----------------------------------------------------------------------- prefixes
LONG_PREFIX = "a234567890b234567890c234567890d234567890e234567890f234567890"  # 60 chars


@needs_cc
@pytest.mark.parametrize("prefix", ["hd", "HD", "x", "ctrl_1", LONG_PREFIX])
def test_every_valid_prefix_compiles(tmp_path, prefix):
    """Any valid, unreserved C identifier works as --prefix, including the exporter's own
    internal namespace (hd/HD: internal names are NAME_i_*, never a public name), and the
    built harness gives the same control as with another prefix."""
    spec = load_spec(CONFIGS / "paper_si_ft.yaml")
    pt = plant_tables(spec)
    b = compile_c(generate(pt, prefix), tmp_path / "p", CC)  # -Werror: warning-free
    ref = compile_c(generate(pt, "ref"), tmp_path / "r", CC)
    X = verification_states(pt, count=50)
    np.testing.assert_array_equal(run_harness(b["exe"], X, pt.m)["u"],
                                  run_harness(ref["exe"], X, pt.m)["u"])


@pytest.mark.parametrize("prefix", ["_MATH", "_STDIO", "_x", "__a", "a__b", "ab_", "EDOM2",
                                    "E2", "strtod2", "memx", "isalpha", "tox", "LC_ALL",
                                    "SIGINT", "FP_X", "MATH_X", "DBL_X", "while", "WHILE",
                                    "main", "x" * 65])
def test_reserved_prefixes_refused(cli, tmp_path, prefix):
    """Names the C standard reserves (leading underscore, '__', errno/ctype/string/math
    namespaces, keywords) are refused with exit 2 before anything is written."""
    out = tmp_path / "c"
    r = cli("export", str(CONFIGS / "paper_si_ft.yaml"), "-o", str(out), "--prefix", prefix)
    assert r.exit_code == 2, r.output
    assert "--prefix" in r.output and "Traceback" not in r.output
    assert not out.exists()


def test_default_prefix_avoids_reserved_names():
    for name in ("strange", "_MATH", "E2e", "is-it", "x__y_"):
        p = default_prefix(name)
        assert generate(plant_tables(load_spec(CONFIGS / "paper_si_ft.yaml")), p).prefix == p


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("n", [6, 8, *[pytest.param(k, marks=pytest.mark.xfail(
    strict=False, reason=(
        "long chains: the direct formula above the switch still loses digits; measured "
        "5× the tolerance (relative errors up to 9e-13 for n = 10, 2e-11 for n = 12)")))
    for k in (10, 12)]])
def test_c_matches_high_precision_reference_long_chains(tmp_path, n):
    """The exported C (double) for μ = −0.1 chains up to n = 12 against the Arb reference
    (tests/hp_reference.py, exact G_d), within the conditioning tolerance
    (hp_reference.tolerance) — not merely against the Python implementation."""
    pytest.importorskip("flint")
    from hp_reference import Reference, tolerance

    from homdisc_cli.synthesis.design import design_controller

    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1] = 1.0
    d = design_controller(A=A, B=B, mu=-0.1, rho=1.0)
    h = 0.05
    pt = plant_tables(design=d, h=h)
    b = compile_c(generate(pt, "ch"), tmp_path / "c", CC)
    rng = np.random.default_rng(n)
    _, Y = d.dil.lognorm(rng.normal(size=(3, n)), return_projection=True)
    coef = abs(d.mu) * d.rho * n * h
    X = np.concatenate([d.dil.apply(np.full(3, np.log(de / coef) / d.mu), Y)
                        for de in (1e-4, 0.02, 0.2, 0.5, 0.8)])
    U = run_harness(b["exe"], X, 1)["u"][:, 0]
    R = Reference(d, h)
    for x, u in zip(X, U, strict=True):
        r = R.u(x)
        assert abs(u - r) <= tolerance(d, R, x, R.kappa(x)) * abs(r), (n, list(x), u, r)


# ----------------------------------------------------------------------- single precision
#: where ``--precision single --verify`` does not pass, and why (measured; see
#: docs/outputs.md): no float evaluation of these formulas reaches the flat 1e-3 there
SINGLE_NOT_PASSING = {
    "pendulum_ft": "A not nilpotent: far out δ_eff and ŝ fall below the float range, so "
                   "the O(ŝ) part of the direct formula is lost (errors ~1e4 at 1e250)",
    "dc_motor_ft": "A not nilpotent and G_d not diagonal: the eigen-coordinates lose the "
                   "fast components beyond the float range",
    "dc_motor_fxt": "as dc_motor_ft",
    "tune_chain6": "n = 6: errors up to 2.2e-3 at states with κ_x ≈ 1e3, within "
                   "0.11·ε_float·κ_x of the Arb reference, but above the flat 1e-3",
}


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("scheme", ["consistent", "explicit"])
@pytest.mark.parametrize("cfg", [c.stem for c in sorted(CONFIGS.glob("*.yaml"))])
def test_single_precision_verify_on_every_shipped_config(cfg, scheme):
    """`export --precision single --verify` (float arithmetic throughout) against the
    double reference on 1e4 states from 1e-300 to 1e300: passes everywhere except where
    SINGLE_NOT_PASSING says why (strict: a config that starts passing must leave it)."""
    spec = load_spec(CONFIGS / f"{cfg}.yaml")
    try:
        pt = plant_tables(spec, scheme=scheme)
    except DesignError as e:
        pytest.skip(f"{cfg}: export does not support it: {e}")
    rep = verify_export(generate(pt, "ctl", scheme, "single"), pt, spec, timing=False)
    if scheme == "consistent" and cfg in SINGLE_NOT_PASSING:
        assert not rep.passed, f"{cfg} passes in single precision now: update the list"
        pytest.xfail(SINGLE_NOT_PASSING[cfg])
    assert rep.passed, rep.to_dict()["comparison"]
