"""Figures build and render without any warning for trajectories with exact zeros, huge
values and divergence; one column per scheme, three rows (states, control, norms)."""

from __future__ import annotations

import io
import warnings

import numpy as np
import pytest
from conftest import CONFIGS

from homdisc_cli.output.plotting import comparison_figure
from homdisc_cli.registry import SCHEME_TITLES
from homdisc_cli.schemes.sampling import make_scheme
from homdisc_cli.simulation.simulate import simulate
from homdisc_cli.spec.config import load_spec
from homdisc_cli.synthesis.design import design_controller


@pytest.fixture(scope="module")
def design_h():
    spec = load_spec(CONFIGS / "paper_si_ft.yaml")
    return design_controller(**spec.design_kwargs()), float(spec.h)


def _run(d, h, name, x0, t_final=1.0, **kw):
    return simulate(d.A, d.B, h, make_scheme(name, d, h), np.asarray(x0, dtype=float),
                    t_final, **kw)


def _render(results, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning (numpy, matplotlib) fails the test
        fig = comparison_figure(results, **kw)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=40)
    assert buf.getvalue().startswith(b"\x89PNG")
    return fig


def test_from_exact_zero_and_from_huge_states(design_h):
    d, h = design_h
    n = d.A.shape[0]
    zero = _run(d, h, "consistent", np.zeros(n))
    assert np.all(zero.x == 0)  # nothing to draw on the log axis
    huge = _run(d, h, "consistent", np.full(n, 1e300), t_final=2 * h,
                divergence_bound=np.inf)
    assert np.all(np.isfinite(huge.x)) and np.abs(huge.x).max() > 1e299
    fig = _render([zero, huge], title="zero and 1e300",
                  hnorms={"consistent": np.zeros(len(zero.t))})
    axes = fig.get_axes()
    assert len(axes) == 3 * 2
    assert axes[0].get_title() == SCHEME_TITLES["consistent"]


def test_diverged_column_and_one_column(design_h):
    d, h = design_h
    n = d.A.shape[0]
    # a coarse explicit loop chatters up to ~4e4: a bound of 1e4 reports a divergence
    div = _run(d, 20 * h, "explicit", np.full(n, 10.0), t_final=4000 * h,
               divergence_bound=1e4)
    assert div.diverged
    ok = _run(d, h, "consistent", np.ones(n))
    fig = _render([div, ok])
    assert len(fig.get_axes()) == 3 * 2
    texts = [t.get_text() for a in fig.get_axes() for t in a.texts]
    assert any(t.startswith("DIVERGED at t =") for t in texts)
    assert len(_render([ok]).get_axes()) == 3
