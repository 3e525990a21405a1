"""The YAML spec loader (SPEC §13): valid specs load, every bad input is a
one-line SpecError that names the field."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import BAD_SPECS, CHAIN3, CONFIGS, X_FT, chain3, multi

from homdisc_cli.errors import HomdiscError, SpecError
from homdisc_cli.spec.config import load_spec, parse_spec, spec_json_schema
from homdisc_cli.spec.models import (
    NORMALIZATIONS,
    OBJECTIVES,
    SCHEMES,
    Spec,
    controllability_index,
)

# ---------------------------------------------------------------------------
# valid specs


def test_valid_spec_arrays_and_defaults(write_spec):
    s = load_spec(write_spec(CHAIN3))
    assert isinstance(s, Spec)
    assert s.name == "chain3"
    assert (s.n, s.m, s.n_tilde) == (3, 1, 3)
    A, B = s.A_array(), s.B_array()
    assert A.dtype == float and B.dtype == float
    np.testing.assert_array_equal(A, np.diag([1.0, 1.0], 1))
    np.testing.assert_array_equal(B, [[0.0], [0.0], [1.0]])
    np.testing.assert_array_equal(s.x0_array(), [1.0, -1.0, 0.0])
    assert not s.is_multi
    assert s.mu_values == [-0.25] and s.rho_values == [1.0]
    assert s.h == 0.05
    # defaults
    assert s.design.objective is None  # = design core's default
    assert s.design.normalization == "x11"
    assert s.X_array() is None and s.Y_array() is None
    assert s.simulation.schemes == list(SCHEMES)
    assert s.simulation.settle_tol == 1e-9
    assert s.simulation.divergence_bound == 1e12
    assert s.simulation.intersample == 0
    assert s.noise is None
    c = s.certify
    assert (c.delta_points, c.sphere_points, c.k_max, c.seed) == (200, 2000, 10, 0)
    assert c.delta_min_fraction == 1e-3


def test_name_defaults_to_file_stem(write_spec):
    d = chain3()
    del d["name"]
    s = load_spec(write_spec(d, name="my_plant.yaml"))
    assert s.name == "my_plant"


def test_flat_B_is_a_column_and_flat_Y_a_row(write_spec):
    X = X_FT
    Y = [2.8828, -39.4523, -49.3488]
    s = load_spec(write_spec(chain3(B=[0, 0, 1], design={"X": X, "Y": Y})))
    assert s.B_array().shape == (3, 1)
    assert s.Y_array().shape == (1, 3)
    np.testing.assert_array_equal(s.X_array(), X)


def test_design_kwargs_single_input(write_spec):
    s = load_spec(write_spec(chain3(design={"objective": "min_cond", "normalization": "trace"})))
    kw = s.design_kwargs()
    assert set(kw) == {"A", "B", "mu", "rho", "X", "Y", "normalization", "objective",
                       "method"}
    assert kw["mu"] == -0.25 and kw["rho"] == 1.0
    assert kw["objective"] == "min_cond" and kw["normalization"] == "trace"
    assert kw["X"] is None and kw["Y"] is None


def test_integers_accepted_as_numbers(write_spec):
    s = load_spec(write_spec(chain3(mu=-1, rho=2, h=1)))
    assert s.mu_values == [-1.0] and s.rho_values == [2.0] and s.h == 1.0


def test_mu_bounds_inclusive(write_spec):
    assert load_spec(write_spec(chain3(mu=-1))).mu_values == [-1.0]
    assert load_spec(write_spec(chain3(mu=1 / 3))).mu_values == [pytest.approx(1 / 3)]


def test_n_tilde_smaller_than_n_for_multi_input(write_spec):
    # two chains of sizes 3 and 2: ñ = 3, so mu ≤ 1/n_i per block still applies
    s = load_spec(write_spec(multi()))
    assert s.n_tilde == 3
    assert s.is_multi
    assert (s.n, s.m) == (5, 2)
    assert s.block_sizes == [3, 2]
    assert s.mu_values == [-0.25, -1.0] and s.rho_values == [1.0, 2.0]
    blocks = s.block_arrays()
    assert [a.shape for a, _ in blocks] == [(3, 3), (2, 2)]
    assert [b.shape for _, b in blocks] == [(3, 1), (2, 1)]
    np.testing.assert_array_equal(blocks[1][1], [[0.0], [1.0]])
    kw = s.multi_design_kwargs()
    assert kw["blocks"] == [3, 2] and kw["overrides"] == [None, None]
    with pytest.raises(SpecError):
        s.design_kwargs()


def test_multi_scalar_mu_broadcasts(write_spec):
    s = load_spec(write_spec(multi(mu=-0.3, rho=1.5)))
    assert s.mu_values == [-0.3, -0.3] and s.rho_values == [1.5, 1.5]


def test_multi_block_overrides(write_spec):
    X2 = [[1.0, -4.0], [-4.0, 63.0]]
    Y2 = [[-39.0, -126.0]]
    s = load_spec(write_spec(multi(design={"blocks_override": [None, {"X": X2, "Y": Y2}]})))
    ov = s.multi_design_kwargs()["overrides"]
    assert ov[0] is None
    np.testing.assert_array_equal(ov[1][0], X2)
    np.testing.assert_array_equal(ov[1][1], Y2)
    s = load_spec(write_spec(multi(design={"blocks_override": [{}, None]})))
    assert s.multi_design_kwargs()["overrides"] == [None, None]


def test_single_block_list_is_single_input(write_spec):
    s = load_spec(write_spec(chain3(blocks=[3], mu=[-0.25], rho=[1.0])))
    assert not s.is_multi and s.mu_values == [-0.25]


def test_noise_models(write_spec):
    s = load_spec(
        write_spec(
            chain3(
                noise={
                    "perturbation": {"kind": "sinusoid", "amplitude": 0.1, "frequency": 2.0},
                    "measurement": {"kind": "gaussian", "std": 0.01, "seed": 4},
                }
            )
        )
    )
    p, m = s.noise.perturbation, s.noise.measurement
    assert p.phase_value == 0.0 and p.clip_value is None
    assert m.clip_value == pytest.approx(0.03) and m.seed_value == 4
    # "none" ignores the other fields so a signal can be switched off in place
    s = load_spec(write_spec(chain3(noise={"perturbation": {"kind": "none", "amplitude": 3}})))
    assert s.noise.perturbation.kind == "none"


def test_every_shipped_config_loads():
    files = sorted(CONFIGS.glob("*.yaml"))
    assert len(files) >= 7
    for f in files:
        s = load_spec(f)
        assert s.name
        assert s.simulation.t_final > 0


def test_paper_configs_values():
    s = load_spec(CONFIGS / "paper_si_ft.yaml")
    assert s.mu_values == [-0.25] and s.h == 0.05 and s.simulation.x0 == [1, -1, 0]
    assert s.X_array()[2, 2] == 49.3488
    s = load_spec(CONFIGS / "paper_si_fxt.yaml")
    assert s.mu_values == [0.25] and s.h == 0.2 and s.simulation.x0 == [110, -110, 0]


@pytest.mark.parametrize("fname", ["paper_remark_n2.yaml", "paper_remark_n2_mu_half.yaml"])
def test_remark_closed_form_configs(fname):
    """The Remark's X, Y in the configs are its closed form and satisfy the LMI exactly."""
    s = load_spec(CONFIGS / fname)
    mu, rho = s.mu_values[0], s.rho_values[0]
    X = np.array(
        [[1, -rho * (1 - mu)], [-rho * (1 - mu), 7 * (2 - mu) ** 2 * rho**2 * (1 - mu) / 8]]
    )
    Y = rho**2 * (2 - mu) * (1 - mu) * np.array([[(8 - 7 * (2 - mu)) / 8, -7 * rho * (2 - mu) / 8]])
    np.testing.assert_allclose(s.X_array(), X, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.Y_array(), Y, rtol=0, atol=1e-12)
    A, B = s.A_array(), s.B_array()
    Gd = np.diag([1 - mu, 1.0])
    R = A @ X + X @ A.T + B @ Y + Y.T @ B.T + rho * (Gd @ X + X @ Gd.T)
    assert np.abs(R).max() < 1e-12


def test_rotated_config_is_nilpotent_and_controllable():
    s = load_spec(CONFIGS / "sdp_nilpotent_rotated.yaml")
    A, B = s.A_array(), s.B_array()
    assert np.abs(np.linalg.matrix_power(A, 3)).max() == 0
    T = np.array([[1, 0, 1], [1, 1, 2], [0, -1, 0]])
    J = np.diag([1.0, 1.0], 1)
    np.testing.assert_array_equal(A @ T, T @ J)
    np.testing.assert_array_equal(B[:, 0], T[:, 2])


def test_controllability_index():
    J = np.diag([1.0, 1.0, 1.0], 1)
    assert controllability_index(J, np.eye(4)[:, [3]]) == (4, 4)
    assert controllability_index(J, np.eye(4)[:, [0]]) == (None, 1)
    assert controllability_index(J, np.eye(4)[:, [1, 3]]) == (2, 4)
    # scale invariance of the rank test
    assert controllability_index(1e-6 * J, 1e-6 * np.eye(4)[:, [3]])[0] == 4


def test_parse_spec_dict_and_errors():
    s = parse_spec(chain3(), source="<test>")
    assert s.source == "<test>" and s.name == "chain3"
    with pytest.raises(SpecError, match=r"^<test>: rho: must be > 0"):
        parse_spec(chain3(rho=-1), source="<test>")


def test_spec_error_is_homdisc_error():
    assert issubclass(SpecError, HomdiscError)


def test_json_schema():
    sch = spec_json_schema()
    json.dumps(sch)
    for key in ("A", "B", "mu", "rho", "h", "blocks", "design", "simulation", "noise", "certify"):
        assert key in sch["properties"]
    assert set(sch["required"]) >= {"A", "B", "mu", "rho", "h"}
    assert "simulation" not in sch["required"]  # design / certify do without it
    assert sch["additionalProperties"] is False


def test_names_agree_with_numeric_core():
    import importlib

    from homdisc_cli.schemes import sampling

    design = importlib.import_module("homdisc_cli.synthesis.design")

    assert set(OBJECTIVES) == set(design.OBJECTIVES)
    assert set(NORMALIZATIONS) == set(design.NORMALIZATIONS)
    assert tuple(SCHEMES) == tuple(sampling.SCHEMES)


# ---------------------------------------------------------------------------
# bad specs


@pytest.mark.parametrize("case", sorted(BAD_SPECS))
def test_bad_spec_one_line_error_naming_the_field(case, write_spec):
    spec, expected = BAD_SPECS[case]
    path = write_spec(spec, case=case)
    with pytest.raises(SpecError) as ei:
        load_spec(path)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: "), msg
    for text in expected:
        assert text in msg, f"{text!r} not in {msg!r}"


def test_missing_file(tmp_path):
    p = tmp_path / "nope.yaml"
    with pytest.raises(SpecError, match=r"nope\.yaml: no such file"):
        load_spec(p)


def test_directory_instead_of_file(tmp_path):
    with pytest.raises(SpecError, match="is a directory"):
        load_spec(tmp_path)


def test_python_tag_is_not_executed(tmp_path):
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.yaml"
    p.write_text(f"name: !!python/object/apply:os.system ['touch {marker}']\n")
    with pytest.raises(SpecError, match="unsupported YAML tag"):
        load_spec(p)
    assert not marker.exists()


def test_all_errors_listed_unknown_keys_first(write_spec):
    with pytest.raises(SpecError) as ei:
        load_spec(write_spec(chain3(h=-1, tmax=1, rho="x")))
    msg = str(ei.value)
    assert "\n" not in msg
    pos = [msg.index(f"{f}: ") for f in ("tmax", " rho", " h")]
    assert pos == sorted(pos)
    assert "unknown key" in msg and "Input should be greater than 0" in msg


def test_unknown_key_did_you_mean(write_spec):
    with pytest.raises(SpecError, match=r"rhoo: unknown key \(did you mean 'rho'\?\)"):
        load_spec(write_spec(chain3(rhoo=1)))
    spec = chain3()
    spec["simulation"]["tfinal"] = 3
    with pytest.raises(SpecError, match=r"simulation.tfinal: unknown key \(did you mean "
                                         r"'t_final'\?\)"):
        load_spec(write_spec(spec))


def test_error_list_is_capped(write_spec):
    from homdisc_cli.spec.config import MAX_LISTED_ERRORS

    extra = {f"zz{i}": 1 for i in range(MAX_LISTED_ERRORS + 3)}
    with pytest.raises(SpecError, match=r"\(and 3 more error\(s\)\)") as ei:
        load_spec(write_spec(chain3(**extra)))
    assert str(ei.value).count("unknown key") == MAX_LISTED_ERRORS


def test_roundtrip_dump_and_reload(tmp_path):
    s = load_spec(CONFIGS / "paper_si_ft.yaml")
    p = tmp_path / "again.yaml"
    p.write_text(yaml.safe_dump(s.model_dump(exclude_none=True)))
    s2 = load_spec(p)
    assert s2.model_dump() == s.model_dump()


def test_load_accepts_str_path():
    assert load_spec(str(CONFIGS / "paper_si_ft.yaml")).name == "paper-si-ft"
    assert isinstance(Path(load_spec(CONFIGS / "paper_si_ft.yaml").source), Path)


def test_exponent_floats_without_dot_are_numbers(tmp_path):
    """YAML 1.1 reads `1e-9` as a string; the spec loader reads it as YAML 1.2 does."""
    from homdisc_cli.spec.config import load_spec

    p = tmp_path / "s.yaml"
    p.write_text(
        "A: [[0, 1], [0, 0]]\nB: [[0], [1]]\nmu: -5e-1\nrho: 2E0\nh: 5e-2\n"
        "simulation: {x0: [1e-300, -1e+2], t_final: 1, settle_tol: 1e-9}\n"
    )
    sp = load_spec(p)
    assert (sp.mu, sp.rho, sp.h) == (-0.5, 2.0, 0.05)
    assert sp.simulation.settle_tol == 1e-9 and list(sp.simulation.x0) == [1e-300, -100.0]
    p.write_text("A: [[0, 1], [0, 0]]\nB: [[0], [1]]\nmu: 1e\nrho: 1\nh: 0.1\n"
                 "simulation: {x0: [1, 0], t_final: 1}\n")
    with pytest.raises(SpecError, match="mu"):
        load_spec(p)  # '1e' is not a number: still a string, still rejected
