"""The generated C as an embedded reviewer reads it: template files shipped as package data,
ASCII only, clean under a strict warning set for every shipped config, and no subnormal
input handed to the actuator once the loop has converged.

The compiling tests are skipped with the reason when no C compiler is found.
"""

from __future__ import annotations

import re
import subprocess
import sys
import zipfile
from importlib import resources

import numpy as np
import pytest
from conftest import CONFIGS, ROOT

from homdisc_cli.core import constants
from homdisc_cli.errors import DesignError
from homdisc_cli.export import generate, plant_tables
from homdisc_cli.export.codegen import TEMPLATES
from homdisc_cli.export.verify import (
    STRICT_CFLAGS,
    CController,
    compile_c,
    find_compiler,
    reference_scheme,
    run_harness,
)
from homdisc_cli.simulation.simulate import simulate
from homdisc_cli.spec.config import load_spec

CC = find_compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler found (set CC or install cc)")
SHIPPED = sorted(p.stem for p in CONFIGS.glob("*.yaml"))


# ----------------------------------------------------------------------- templates
def test_templates_are_package_data_and_ascii():
    tdir = resources.files("homdisc_cli.export") / "templates"
    names = sorted(p.name for p in tdir.iterdir() if p.name.endswith(".tmpl"))
    assert names == sorted(TEMPLATES)
    for name in names:
        raw = (tdir / name).read_bytes()
        bad = [i for i, c in enumerate(raw) if c > 127]
        assert not bad, f"{name}: non-ASCII byte at offset {bad[0]}"
        # no numeric guard typed into a template: they are filled from homdisc_cli.core.constants
        text = raw.decode("ascii")
        for guard in ("709", "700.0", "600.0", "2.2250738585072014e-308", "4e-16", "1e-08"):
            assert guard not in text, f"{name}: literal {guard}"


def test_pyproject_ships_the_templates():
    """The wheel's package data is declared (the built wheel is checked in the next test
    when the 'build' step is available)."""
    text = (ROOT / "pyproject.toml").read_text()
    assert re.search(r'"homdisc_cli\.export"\s*=\s*\["templates/\*\.tmpl"\]', text)


@pytest.mark.slow
def test_built_wheel_contains_the_templates(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "-w", str(tmp_path),
                        "--no-deps", "-q"], capture_output=True,
                       text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot build a wheel here: {r.stderr.strip()[-200:]}")
    (whl,) = tmp_path.glob("homdisc-*.whl")
    names = set(zipfile.ZipFile(whl).namelist())
    for t in TEMPLATES:
        assert f"homdisc_cli/export/templates/{t}" in names


@pytest.mark.parametrize("precision", ["double", "single"])
@pytest.mark.parametrize("scheme", ["consistent", "explicit"])
def test_generated_files_are_ascii_with_designated_initializers(scheme, precision):
    spec = load_spec(CONFIGS / "multi_three_block_fxt.yaml")
    gen = generate(plant_tables(spec, scheme=scheme), "ctl", scheme, precision,
                   source="dir/caf\u00e9 */ x /*.yaml")
    for name, text in gen.files.items():
        if name.endswith((".c", ".h")):
            assert text.isascii(), name
    c = gen.files["ctl.c"]
    # one designated initializer per block, no positional one
    assert c.count("        .n = ") == 3 and c.count(".offset = ") == 3
    assert "*/ x" not in c and "/*.yaml" not in c  # the name cannot close/open a comment
    if precision == "single":
        body = c[c.index("/* block 1:"):c.index("/* numbers of the double interface")]
        body = re.sub(r"/\*.*?\*/", "", body, flags=re.S)  # comments name mu, rho
        # float tables and initializers: every floating literal carries the f suffix
        lits = re.findall(r"(?<![\w.])(\d+\.\d*(?:e[-+]?\d+)?|\d+e[-+]?\d+)(f?)\b", body)
        assert lits and all(f == "f" for _, f in lits), [v for v, f in lits if not f][:5]
        _assert_float_throughout(c)


def _assert_float_throughout(c: str) -> None:
    """Single precision computes in float: no double math function is called, and the
    word double appears only at the interface (x, u and their maximum) and in the exact
    power-of-two conversions (ldexp of a float converted to double)."""
    code = re.sub(r"/\*.*?\*/", "", c, flags=re.S)
    code = re.sub(r'"[^"\n]*"', '""', code)
    called = set(re.findall(r"\b(exp|log|log1p|expm1|sin|cos|copysign|pow|sqrt|floor)\s*\(",
                            code))
    assert not called, called
    allowed = (r"const double \*x\b", r"double \*u\b", r"const double x\[", r"double u\[",
               r"double mx\b", r"double v = fabs\(x\[i\]\)", r"ldexp\(\(double\)",
               r"static double \w+_wide_diff\(")
    rest = code
    for pat in allowed:
        rest = re.sub(pat, "", rest)
    lines = [ln.strip() for ln in rest.splitlines() if re.search(r"\bdouble\b", ln)]
    assert not lines, lines


# ----------------------------------------------------------------------- strict flags
def _tables_or_skip(cfg, scheme):
    try:
        return plant_tables(load_spec(CONFIGS / f"{cfg}.yaml"), scheme=scheme)
    except DesignError as e:  # e.g. a plant export does not support (not in block form)
        pytest.skip(f"{cfg}: export does not support it: {e}")


@needs_cc
@pytest.mark.parametrize("scheme", ["consistent", "explicit"])
@pytest.mark.parametrize("cfg", SHIPPED)
def test_every_shipped_config_compiles_under_strict_flags(tmp_path, cfg, scheme):
    pt = _tables_or_skip(cfg, scheme)
    for precision in ("double", "single"):
        gen = generate(pt, "ctl", scheme, precision, source=cfg)
        d = tmp_path / precision
        d.mkdir()
        for name, text in gen.files.items():
            (d / name).write_text(text)
        r = subprocess.run([CC, *STRICT_CFLAGS, "-O2", "-c", "ctl.c", "ctl_test.c"], cwd=d,
                           capture_output=True, text=True)
        assert r.returncode == 0 and r.stderr == "", f"{precision}: {r.stderr}"


# ----------------------------------------------------------------------- flush to zero
@needs_cc
@pytest.mark.parametrize("precision", ["double", "single"])
def test_converged_loop_gets_exact_zero_not_subnormal(tmp_path, precision):
    """paper_si_ft (mu < 0, finite time): run three times the spec's horizon, so that the
    state decays through the subnormal range; every u the C returns is 0 or normal, and
    the Python reference does produce subnormal inputs on those states (so the check can
    fail)."""
    spec = load_spec(CONFIGS / "paper_si_ft.yaml")
    pt = plant_tables(spec)
    gen = generate(pt, "ctl", "consistent", precision)
    b = compile_c(gen, tmp_path, CC)
    c = CController(b["lib"], "ctl", pt.n, pt.m, "consistent")
    seen = []
    call = c.control

    def record(x):
        u = call(x)
        seen.append((np.array(x, dtype=float), u.copy()))
        return u

    c.control = record
    A = np.asarray(pt.reference.A, dtype=float)
    B = np.asarray(pt.reference.B, dtype=float)
    simulate(A, B, pt.h, c, spec.x0_array(), 3 * float(spec.simulation.t_final))
    U = np.array([u for _, u in seen])
    assert np.all((U == 0.0) | (np.abs(U) >= constants.TINY))
    assert np.all(np.array(c.statuses) == 0)
    X_seen = np.array([x for x, _ in seen])
    assert np.any((U[:, 0] == 0.0) & np.any(X_seen != 0, axis=1))  # converged, x != 0
    # the same states in the reference: subnormal inputs exist there
    ref = reference_scheme(pt, "consistent")
    tiny_states = [x for x, _ in seen if 0 < np.abs(x).max() < 1e-300]
    assert tiny_states
    U_ref = np.array([np.asarray(ref.control(x), dtype=float) for x in tiny_states])
    assert np.any((U_ref != 0) & (np.abs(U_ref) < constants.TINY))
    # and through the harness (the control_info path): subnormal states give u = 0 exactly
    X = np.array(tiny_states)
    out = run_harness(b["exe"], X, pt.m)
    sub = (out["u"] != 0) & (np.abs(out["u"]) < constants.TINY)
    assert not sub.any()
    assert np.all(out["u"][np.abs(U_ref) < constants.TINY] == 0.0)


def test_readme_documents_flush_to_zero():
    spec = load_spec(CONFIGS / "paper_si_ft.yaml")
    gen = generate(plant_tables(spec), "ctl")
    assert "smallest normal double" in gen.files["README.md"]
    doc = (ROOT / "docs" / "outputs.md").read_text()
    assert "smallest normal double" in doc


def test_strict_flags_are_the_documented_ones():
    doc = (ROOT / "docs" / "outputs.md").read_text()
    for flag in STRICT_CFLAGS:
        assert flag in doc, flag
