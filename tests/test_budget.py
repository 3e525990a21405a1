"""Budgets before work (issue 14): oversized requests are refused at once, with the
estimate, before anything is allocated; --allow-large lifts the check."""

from __future__ import annotations

import json
import time
import tracemalloc

import pytest
from conftest import X_FT, Y_FT

from homdisc_cli.app.certify import compute_certify
from homdisc_cli.app.design import design_gains
from homdisc_cli.app.simulate import compute_simulate
from homdisc_cli.spec import budget
from homdisc_cli.spec.config import parse_spec

CHAIN3 = {
    "A": [[0, 1, 0], [0, 0, 1], [0, 0, 0]], "B": [[0], [0], [1]], "mu": -0.25, "rho": 1.0,
    "h": 0.05,
    "design": {"X": X_FT,
               "Y": Y_FT},
    "simulation": {"x0": [1, -1, 0], "t_final": 1.0, "schemes": ["explicit", "consistent"]},
}


def _spec(**over):
    d = json.loads(json.dumps(CHAIN3))
    for k, v in over.items():
        a, _, b = k.partition(".")
        if b:
            d[a][b] = v
        else:
            d[a] = v
    return parse_spec(d, "s.yaml")


def _chain(n):
    A = [[1.0 if j == i + 1 else 0.0 for j in range(n)] for i in range(n)]
    return parse_spec({"A": A, "B": [[0.0]] * (n - 1) + [[1.0]], "mu": -1 / n, "rho": 1.0,
                       "h": 0.05, "simulation": {"x0": [1.0] * n, "t_final": 1.0}}, "c.yaml")


def _refused_fast(fn, match):
    tracemalloc.start()
    t0 = time.process_time()
    with pytest.raises(budget.BudgetError, match=match) as e:
        fn()
    cpu = time.process_time() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 64 * 2**20, peak  # refused before allocating
    assert cpu < 5
    assert "--allow-large" in str(e.value)
    return str(e.value)


@pytest.mark.parametrize("kw,match", [
    ({"t_final": 1e9}, "samples = 2e"),
    ({"t_final": 1e6}, "of computing"),
    ({"intersample": 10**9}, "recorded points"),
    ({"intersample": 10**6}, "memory"),
])
def test_simulate_refused(kw, match):
    s = _spec()
    _refused_fast(lambda: compute_simulate(s, **kw), match)


@pytest.mark.parametrize("args", [(10**9, None, None), (None, 10**9, None), (None, None, 10**9),
                                  (10**5, 10**5, None)])
def test_certify_refused(args):
    s = _spec()
    _refused_fast(lambda: compute_certify(s, *args, progress=False), "certify: too large")


@pytest.mark.parametrize("n", [100, 300])
def test_large_chain_design_refused(n):
    s = _chain(n)
    msg = _refused_fast(lambda: design_gains(s), "design: too large")
    assert f"states = {n}" in msg


def test_ordinary_requests_pass():
    s = _spec()
    for est in (budget.simulate_estimate(s, ["explicit", "full", "consistent", "semi_implicit",
                                            "continuous"], 8.0, 0),
                budget.certify_estimate(s, 200, 2000, 10),
                budget.design_estimate(_chain(20))):
        budget.check(est, "x")


def test_allow_large_skips_the_check():
    est = budget.simulate_estimate(_spec(), ["explicit"], 1e9, 0)
    with pytest.raises(budget.BudgetError):
        budget.check(est, "simulate")
    assert budget.check(est, "simulate", allow_large=True) is est


def test_limits_scale_with_machine(tmp_path):
    lim = budget.limits(tmp_path / "not" / "yet")
    assert 256 * 2**20 <= lim["memory_bytes"]
    assert 0 < lim["output_bytes"] <= budget.OUTPUT_LIMIT_BYTES
