"""Shared test helpers: repo paths, spec writers, a CLI runner.

``BAD_SPECS`` (bad inputs with the text the one-line error must contain) is
used by test_config.py (load_spec level) and test_cli_design.py (exit 2).
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"

#: the paper's printed solutions of the LMI (10) for its n = 3 examples (Section 5, μ = −0.25
#: finite time and μ = 0.25 fixed time); the configs repeat them (tests/test_docs.py checks)
X_FT = [[1.0, -1.5, 0.6063], [-1.5, 3.5187, -4.3984], [0.6063, -4.3984, 49.3488]]
Y_FT = [[2.8828, -39.4523, -49.3488]]
X_FXT = [[1.0, -0.5, -0.8854], [-0.5, 1.5104, -1.1328], [-0.8854, -1.1328, 8.5707]]
Y_FXT = [[2.4609, -6.5883, -8.5707]]

CHAIN3: dict[str, Any] = {
    "name": "chain3",
    "A": [[0, 1, 0], [0, 0, 1], [0, 0, 0]],
    "B": [[0], [0], [1]],
    "mu": -0.25,
    "rho": 1.0,
    "h": 0.05,
    "simulation": {"x0": [1, -1, 0], "t_final": 8.0},
}

# a valid two-block spec (Assumption 2): chain of 3 and chain of 2, one coupling
MULTI: dict[str, Any] = {
    "name": "cascade",
    "A": [
        [0, 1, 0, 0, 0],
        [0, 0, 1, 0, 0],
        [0, 0, 0, 1, 0],
        [0, 0, 0, 0, 1],
        [0, 0, 0, 0, 0],
    ],
    "B": [[0, 0], [0, 0], [1, 0], [0, 0], [0, 1]],
    "blocks": [3, 2],
    "mu": [-0.25, -1.0],
    "rho": [1.0, 2.0],
    "h": 0.05,
    "simulation": {"x0": [1, -1, 0, 1, 0], "t_final": 8.0},
}


#: the paper's Remark (n = 2, given X, Y) on a small certify grid: a spec that every stage
#: runs in well under a second (no name: callers prepend one)
REMARK_SMALL = """\
A: [[0, 1], [0, 0]]
B: [[0], [1]]
mu: -1.0
rho: 2.0
h: 0.05
design:
  X: [[1.0, -4.0], [-4.0, 63.0]]
  Y: [[-39.0, -126.0]]
simulation:
  x0: [1, 0]
  t_final: 1.0
certify: {delta_points: 8, sphere_points: 40, k_max: 3}
"""


#: the shipped designs both fast-path test files compare their paths on
FAST_PATH_CONFIGS = ("paper_si_ft", "paper_si_fxt", "paper_remark_n2", "sdp_nilpotent_rotated",
                     "tune_chain6")


@functools.cache
def design_and_sampler(name: str):
    """(spec, design, Sampler at the spec's h) of a shipped config, built once per run."""
    from homdisc_cli.schemes.sampling import Sampler
    from homdisc_cli.spec.config import load_spec
    from homdisc_cli.synthesis.design import design_controller

    sp = load_spec(CONFIGS / f"{name}.yaml")
    d = design_controller(**sp.design_kwargs())
    return sp, d, Sampler(d, sp.h)


def config_design(name: str):
    """The design of a shipped config (``configs/<name>.yaml``)."""
    from homdisc_cli.spec.config import load_spec
    from homdisc_cli.synthesis.design import design_controller

    return design_controller(**load_spec(CONFIGS / f"{name}.yaml").design_kwargs())


def unit_samples(d, N: int, seed: int) -> np.ndarray:
    """N seeded Gaussian directions scaled to ‖v‖_P = 1 for the design d (rows)."""
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((N, d.n))
    return X / np.sqrt(np.einsum("ij,jk,ik->i", X, d.P, X))[:, None]


def chain3(**changes: Any) -> dict[str, Any]:
    """A valid single-input spec dict with top-level keys replaced."""
    d = copy.deepcopy(CHAIN3)
    d.update(copy.deepcopy(changes))
    return d


def multi(**changes: Any) -> dict[str, Any]:
    d = copy.deepcopy(MULTI)
    d.update(copy.deepcopy(changes))
    return d


def _sim(**changes: Any) -> dict[str, Any]:
    s = copy.deepcopy(CHAIN3["simulation"])
    s.update(changes)
    return s


_UNIFORM = {"kind": "uniform", "amplitude": 0.01, "seed": 1}

# id -> (spec dict or raw YAML text, substrings the one-line error must contain)
BAD_SPECS: dict[str, tuple[dict[str, Any] | str, list[str]]] = {
    "malformed_yaml": ("A: [[0, 1], [0, 0]\nB: [\n", ["invalid YAML", "line"]),
    "bad_indent_yaml": ("A: [[0]]\n  B: x\n: -\n", ["invalid YAML"]),
    "python_tag": (
        "A: !!python/object/apply:os.system ['echo pwned']\nB: [[1]]\n",
        ["unsupported YAML tag", "python/object"],
    ),
    "empty_file": ("", ["empty spec"]),
    "top_level_list": ("- 1\n- 2\n", ["top level must be a mapping"]),
    "duplicate_key": (
        yaml.safe_dump(chain3()) + "mu: 0.1\n",
        ["duplicate key 'mu'"],
    ),
    "unknown_top_key": (chain3(tmax=3), ["tmax", "unknown key"]),
    "unknown_nested_key": (chain3(simulation=_sim(tfinal=3)), ["simulation.tfinal", "unknown key"]),
    "unknown_noise_key": (
        chain3(noise={"perturbation": {**_UNIFORM, "amp": 1}}),
        ["noise.perturbation.amp", "unknown key"],
    ),
    "unknown_design_key": (chain3(design={"objectve": "min_cond"}), ["design.objectve"]),
    "missing_h": ({k: v for k, v in CHAIN3.items() if k != "h"}, ["h: required"]),
    # (a missing `simulation:` is fine for design/certify; simulate's error is tested in
    # test_usability.py)
    "channel_wrong_rows": (
        chain3(noise={"perturbation": {"kind": "uniform", "amplitude": 0.1,
                                       "channel": [[1], [0]]}}),
        ["noise.perturbation.channel", "n = 3 rows"],
    ),
    "channel_on_measurement": (
        chain3(noise={"measurement": {"kind": "uniform", "amplitude": 0.1,
                                      "channel": "input"}}),
        ["noise.measurement.channel"],
    ),
    "A_not_square": (chain3(A=[[0, 1, 0], [0, 0, 1]]), ["A: must be square", "2×3"]),
    "A_ragged": (chain3(A=[[0, 1, 0], [0, 0], [0, 0, 0]]), ["A: rows have different lengths"]),
    "A_not_matrix": (chain3(A=[0, 1, 0]), ["A[0]"]),
    "A_string_entry": (chain3(A=[[0, "x", 0], [0, 0, 1], [0, 0, 0]]), ["A[0][1]", "number"]),
    "B_wrong_rows": (chain3(B=[[0], [1]]), ["B: must have n = 3 rows"]),
    "B_flat_wrong_length": (chain3(B=[0, 1]), ["B: must have n = 3 rows"]),
    "x0_wrong_length": (chain3(simulation=_sim(x0=[1, 0])), ["simulation.x0", "length n = 3"]),
    "x0_nan": ("x0_nan", ["simulation.x0[1]", "finite"]),
    "A_nan": ("A_nan", ["A[0][1]", "finite"]),
    "B_inf": ("B_inf", ["B[2][0]", "finite"]),
    "rho_zero": (chain3(rho=0), ["rho: must be > 0"]),
    "rho_negative": (chain3(rho=-1.0), ["rho: must be > 0"]),
    "rho_string": (chain3(rho="one"), ["rho: must be a number"]),
    "h_zero": (chain3(h=0), ["h:", "greater than 0"]),
    "h_negative": (chain3(h=-0.1), ["h:", "greater than 0"]),
    "h_bool": (chain3(h=True), ["h:", "number"]),
    "mu_too_large": (chain3(mu=0.5), ["mu: must lie in [-1, 1/ñ]", "0.333333", "got 0.5"]),
    "mu_too_small": (chain3(mu=-1.5), ["mu: must lie in [-1, 1/ñ]", "got -1.5"]),
    "mu_zero": (chain3(mu=0), ["mu: must be nonzero"]),
    "mu_string": (chain3(mu="-1/4"), ["mu: must be a number"]),
    "mu_list_without_blocks": (chain3(mu=[-0.25, -0.5]), ["mu: a list of 2 values needs `blocks`"]),
    "uncontrollable": (
        chain3(B=[[1], [0], [0]]),
        ["A, B: pair is not controllable (rank of [B, AB, ...] is 1 < 3)"],
    ),
    "uncontrollable_zero_B": (
        chain3(B=[[0], [0], [0]]),
        ["A, B: pair is not controllable (rank of [B, AB, ...] is 0 < 3)"],
    ),
    "t_final_zero": (chain3(simulation=_sim(t_final=0)), ["simulation.t_final"]),
    "t_final_below_h": (chain3(simulation=_sim(t_final=0.01)), ["simulation.t_final", "at least"]),
    "unknown_scheme": (
        chain3(simulation=_sim(schemes=["explicit", "implicit"])),
        ["simulation.schemes[1]"],
    ),
    "duplicate_scheme": (
        chain3(simulation=_sim(schemes=["explicit", "explicit"])),
        ["simulation.schemes", "duplicate"],
    ),
    "intersample_negative": (chain3(simulation=_sim(intersample=-1)), ["simulation.intersample"]),
    "noise_bad_kind": (
        chain3(noise={"measurement": {"kind": "pink"}}),
        ["noise.measurement.kind"],
    ),
    "noise_missing_amplitude": (
        chain3(noise={"perturbation": {"kind": "uniform", "seed": 1}}),
        ["noise.perturbation.amplitude: required for kind 'uniform'"],
    ),
    "noise_sinusoid_missing_frequency": (
        chain3(noise={"perturbation": {"kind": "sinusoid", "amplitude": 1}}),
        ["noise.perturbation.frequency: required for kind 'sinusoid'"],
    ),
    "noise_gaussian_missing_std": (
        chain3(noise={"measurement": {"kind": "gaussian", "seed": 3}}),
        ["noise.measurement.std: required for kind 'gaussian'"],
    ),
    "noise_field_not_used": (
        chain3(noise={"perturbation": {**_UNIFORM, "std": 0.1}}),
        ["noise.perturbation.std: not used by kind 'uniform'"],
    ),
    "noise_negative_amplitude": (
        chain3(noise={"perturbation": {"kind": "uniform", "amplitude": -1}}),
        ["noise.perturbation.amplitude"],
    ),
    "certify_delta_points": (chain3(certify={"delta_points": 1}), ["certify.delta_points"]),
    "certify_fraction": (
        chain3(certify={"delta_min_fraction": 1.5}),
        ["certify.delta_min_fraction"],
    ),
    "design_X_without_Y": (
        chain3(design={"X": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}),
        ["design.Y", "together"],
    ),
    "design_X_wrong_shape": (
        chain3(design={"X": [[1, 0], [0, 1]], "Y": [[1, 2]]}),
        ["design.X: must be 3×3"],
    ),
    "design_Y_wrong_shape": (
        chain3(design={"X": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "Y": [[1, 2]]}),
        ["design.Y: must be 1×3"],
    ),
    "design_X_not_symmetric": (
        chain3(design={"X": [[1, 2, 0], [0, 1, 0], [0, 0, 1]], "Y": [[1, 2, 3]]}),
        ["design.X: must be symmetric"],
    ),
    "design_X_not_pd": (
        chain3(design={"X": [[1, 0, 0], [0, -1, 0], [0, 0, 1]], "Y": [[1, 2, 3]]}),
        ["design.X: must be positive definite"],
    ),
    "design_bad_objective": (chain3(design={"objective": "fastest"}), ["design.objective"]),
    "design_bad_normalization": (chain3(design={"normalization": "x22"}), ["design.normalization"]),
    "design_override_single_input": (
        chain3(design={"blocks_override": [None]}),
        ["design.blocks_override: only for multi-input"],
    ),
    "multi_without_blocks": (
        {k: v for k, v in MULTI.items() if k not in ("blocks", "mu", "rho")}
        | {"mu": -0.2, "rho": 1},
        ["blocks: required for multi-input"],
    ),
    "blocks_wrong_sum": (multi(blocks=[3, 3]), ["blocks: sizes [3, 3] sum to 6, expected n = 5"]),
    "blocks_zero_size": (multi(blocks=[5, 0]), ["blocks", ">= 1"]),
    "blocks_count_vs_m": (multi(blocks=[2, 2, 1]), ["blocks: 3 blocks but B has m = 2"]),
    "mu_list_wrong_length": (multi(mu=[-0.25, -1, -1]), ["mu: expected 2 values"]),
    "mu_block_too_large": (multi(mu=[-0.25, 0.75]), ["mu[1]: must lie in [-1, 1/n_2]", "0.5"]),
    "mu_block_zero": (multi(mu=[0, -1]), ["mu[0]: must be nonzero"]),
    "rho_block_negative": (multi(rho=[1, -2]), ["rho[1]: must be > 0"]),
    "B_not_block_diagonal": (
        multi(B=[[0, 0], [0, 0], [1, 1], [0, 0], [0, 1]]),
        ["B: must be block diagonal", "column 2"],
    ),
    "A_not_block_triangular": (
        multi(
            A=[
                [0, 1, 0, 0, 0],
                [0, 0, 1, 0, 0],
                [0, 0, 0, 0, 0],
                [1, 0, 0, 0, 1],
                [0, 0, 0, 0, 0],
            ]
        ),
        ["A: must be block upper triangular"],
    ),
    "block_uncontrollable_globally_too": (
        multi(B=[[0, 0], [0, 0], [1, 0], [0, 1], [0, 0]]),
        ["A, B: pair is not controllable"],
    ),
    # controllable through the coupling A[2][3] but block 1 alone is not
    "block_uncontrollable": (
        multi(
            A=[
                [0, 1, 0, 0, 0],
                [0, 0, 1, 0, 0],
                [0, 0, 0, 1, 0],
                [0, 0, 0, 0, 1],
                [0, 0, 0, 0, 0],
            ],
            B=[[1, 0], [0, 0], [0, 0], [0, 0], [0, 1]],
        ),
        ["A, B: block 1 pair is not controllable", "is 1 < 3"],
    ),
    "multi_design_X_toplevel": (
        multi(design={"X": np.eye(5).tolist(), "Y": [[1] * 5] * 2}),
        ["design.X: multi-input spec", "blocks_override"],
    ),
    "multi_override_wrong_count": (
        multi(design={"blocks_override": [None]}),
        ["design.blocks_override: expected 2 entries"],
    ),
    "multi_override_wrong_shape": (
        multi(design={"blocks_override": [None, {"X": [[1, 0], [0, 1]], "Y": [[1, 2, 3]]}]}),
        ["design.blocks_override[1].Y: must be 1×2"],
    ),
}

# specs that cannot be written as a dict + yaml.safe_dump round trip cleanly
_RAW = {
    "A_nan": "A: [[0, .nan, 0], [0, 0, 1], [0, 0, 0]]\n",
    "B_inf": "B: [[0], [0], [.inf]]\n",
    "x0_nan": "simulation: {x0: [1, .nan, 0], t_final: 8.0}\n",
}


def spec_text(spec: dict[str, Any] | str, case: str | None = None) -> str:
    """YAML text of a spec dict, or the raw text itself."""
    if isinstance(spec, str) and case in _RAW:
        base = {k: v for k, v in CHAIN3.items() if k not in yaml.safe_load(_RAW[case])}
        return yaml.safe_dump(base, sort_keys=False) + _RAW[case]
    if isinstance(spec, str):
        return spec
    return yaml.safe_dump(spec, sort_keys=False)


@pytest.fixture
def write_spec(tmp_path: Path) -> Callable[..., Path]:
    """write_spec(spec_or_text, name="spec.yaml", case=None) -> path of the file."""

    def _write(spec: dict[str, Any] | str, name: str = "spec.yaml", case: str | None = None):
        p = tmp_path / name
        p.write_text(spec_text(spec, case), encoding="utf-8")
        return p

    return _write


@pytest.fixture
def cli() -> Callable[..., Any]:
    """cli(*args) -> click Result (separate .stdout / .stderr)."""
    from typer.testing import CliRunner

    from homdisc_cli.cli import app

    runner = CliRunner()

    def _run(*args: Any) -> Any:
        return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)

    return _run
