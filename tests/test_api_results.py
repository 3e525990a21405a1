"""The package-top API objects hold what the docs say (CertifyResult fields, plots by
file stem, Design objects accepted by certify and simulate)."""

from __future__ import annotations

import pytest
from conftest import CONFIGS

import homdisc_cli as hd
from homdisc_cli.errors import SpecError

REMARK = CONFIGS / "paper_remark_n2.yaml"


@pytest.fixture(scope="module")
def remark():
    return hd.certify(REMARK, delta_points=30, sphere_points=200)


def test_certify_result_fields_are_the_certificates(remark):
    ks = remark.certificate["kstar"]
    assert remark.kstar == ks["found"] == 1
    assert remark.worst == ks["worst"] and 0 < remark.worst < 1
    assert remark.margin == ks["margin"] and remark.margin > 0
    r = remark.refined
    assert r is None or (r["k"] == 1 and r["worst"] <= remark.worst + 1e-12)
    assert "kstar=1" in repr(remark)


@pytest.mark.parametrize("which", ["lambda_min", "theta_worst", "theta"])
def test_plot_by_file_stem(remark, which):
    fig = remark.plot(which)
    assert fig.axes


def test_plot_unknown_name_lists_the_valid_ones(remark):
    with pytest.raises(SpecError, match="lambda_min, theta_worst"):
        remark.plot("theta_best")


def test_design_objects_are_accepted():
    d = hd.design(REMARK)
    c = hd.certify(d, delta_points=30, sphere_points=200)
    spec_c = hd.certify(REMARK, delta_points=30, sphere_points=200)
    assert c.kstar == spec_c.kstar
    assert c.margin == pytest.approx(spec_c.margin, rel=1e-9)
    s = hd.load_spec(REMARK)
    r = hd.simulate(d, "consistent", h=s.h, x0=s.x0_array(), t_final=s.simulation.t_final)
    ref = hd.simulate(REMARK, "consistent")
    assert r.metrics["settling_time"] == ref.metrics["settling_time"]
    with pytest.raises(SpecError, match="h"):
        hd.simulate(d, "consistent", x0=[1, 0], t_final=1.0)
