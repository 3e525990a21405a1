"""`blocks: auto` (issue 19 item 2): a two-input plant not in block form is designed in the
detected block coordinates z = T⁻¹x and run in the user's x.

Independent check: the same plant written in z coordinates with explicit `blocks` (the
transform applied by hand) gives the same trajectory, mapped by T.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from conftest import CONFIGS

from homdisc_cli.core.blockform import block_form_violation
from homdisc_cli.errors import SpecError
from homdisc_cli.spec.config import parse_spec

AUTO = yaml.safe_load((CONFIGS / "two_input_auto.yaml").read_text())


def test_auto_spec_designs_in_block_coordinates():
    from homdisc_cli.app.design import run_design

    A, B = np.array(AUTO["A"], float), np.array(AUTO["B"], float)
    assert block_form_violation(A, B, [2, 3]) is not None
    assert block_form_violation(A, B, [3, 2]) is not None
    spec = parse_spec(copy.deepcopy(AUTO))
    assert spec.is_multi and spec.auto_blocks and spec.block_sizes == [2, 3]
    gains, code = run_design(spec, None)
    assert code == 0
    tf = gains["transform"]
    T = np.array(tf["T"])
    order = [k - 1 for k in tf["input_order"]]
    Az = np.linalg.solve(T, A @ T)
    Bz = np.linalg.solve(T, B[:, order])
    assert block_form_violation(Az, Bz, tf["blocks"]) is None


def _z_spec(spec):
    """The same plant in z = T⁻¹x with explicit blocks (no auto)."""
    tf = spec.transform
    d = copy.deepcopy(AUTO)
    d.update(A=tf.Az.tolist(), B=tf.Bz.tolist(), blocks=list(tf.blocks))
    d["simulation"]["x0"] = tf.to_z(np.array(AUTO["simulation"]["x0"], float)).tolist()
    return parse_spec(d)


def test_auto_certify_and_simulate_in_user_coordinates():
    from homdisc_cli.app.certify import run_certify
    from homdisc_cli.app.simulate import compute_simulate

    spec = parse_spec(copy.deepcopy(AUTO))
    run = run_certify(spec, None, progress=False)
    assert run.exit_code == 0, run.certificate["verdict"]
    zspec = _z_spec(spec)
    zrun = run_certify(zspec, None, progress=False)
    assert [b["kstar"]["found"] for b in run.certificate["blocks"]] == \
        [b["kstar"]["found"] for b in zrun.certificate["blocks"]]
    res = compute_simulate(spec, schemes=["consistent", "explicit"], progress=False)
    zres = compute_simulate(zspec, schemes=["consistent"], progress=False)
    X = res.results["consistent"].x
    Z = zres.results["consistent"].x
    tf = spec.transform
    scale = np.abs(X).max()
    assert np.abs(X - tf.to_x(Z)).max() <= 1e-9 * scale
    assert np.abs(X[-1]).max() <= 1e-9  # settles (finite time, mu < 0)
    assert res.results["explicit"].metrics["residual_amplitude"] > 1e-6


def test_auto_without_block_form_is_refused():
    d = copy.deepcopy(AUTO)
    d.update(A=np.diag([1.0, 1.0], 1).tolist(), B=[[0, 0], [0, 1], [1, 1]],
             simulation={"x0": [1, 0, 0], "t_final": 1.0})
    with pytest.raises(SpecError, match="blocks: auto: .*no block form"):
        parse_spec(d)


def test_missing_blocks_suggests_auto():
    d = copy.deepcopy(AUTO)
    del d["blocks"]
    with pytest.raises(SpecError, match="blocks: auto"):
        parse_spec(d)
