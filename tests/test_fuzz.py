"""Fuzzing the spec (issue 14): random structure and edge values through load + design +
a short simulate / certify. Every run either succeeds or raises homdisc's own errors
(HomdiscError: one line, exit 2) -- never another exception, never a hang. The default
run tries a few dozen specs; ``-m slow`` runs a longer profile."""

from __future__ import annotations

import json
import signal
import warnings
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from homdisc_cli.app.certify import compute_certify
from homdisc_cli.app.simulate import compute_simulate
from homdisc_cli.errors import HomdiscError
from homdisc_cli.spec.config import parse_spec
from homdisc_cli.spec.yamlfile import parse_yaml

EDGE = [0, 0.0, 5e-324, -5e-324, 1e-300, -1e-300, 1e308, -1e308, 1.7e308, 10**30, -(10**30),
        1, -1, 0.5, -0.25, 2, 1e-12, 1e12]
number = st.one_of(st.sampled_from(EDGE), st.floats(allow_nan=False, allow_infinity=False,
                                                    width=64), st.integers(-10**6, 10**6))
BASE = {
    "A": [[0, 1], [0, 0]], "B": [[0], [1]], "mu": -0.5, "rho": 1.0, "h": 0.1,
    "simulation": {"x0": [1, 0], "t_final": 0.5, "schemes": ["explicit", "consistent"]},
    "certify": {"delta_points": 4, "sphere_points": 6, "k_max": 2},
    "noise": {"perturbation": {"kind": "uniform", "amplitude": 0.0, "seed": 1}},
}
PATHS = [("mu",), ("rho",), ("h",), ("A", 0, 1), ("A", 1, 0), ("B", 1, 0), ("B", 0, 0),
         ("simulation", "x0", 0), ("simulation", "t_final"), ("simulation", "settle_tol"),
         ("simulation", "divergence_bound"), ("simulation", "intersample"),
         ("certify", "delta_min_fraction"), ("certify", "k_max"), ("certify", "seed"),
         ("noise", "perturbation", "amplitude")]  # issue 20: amplitude 1e308


def _nest(v, depth):
    for _ in range(depth):
        v = [v]
    return v


@st.composite
def specs(draw):
    d = json.loads(json.dumps(BASE))
    for path in draw(st.lists(st.sampled_from(PATHS), max_size=4, unique=True)):
        tgt = d
        for p in path[:-1]:
            tgt = tgt[p]
        v = draw(number)
        if path[-1] in ("intersample", "k_max", "seed"):
            v = int(v) if isinstance(v, int) or (isinstance(v, float) and abs(v) < 1e18
                                                   and v == int(v)) else v
        tgt[path[-1]] = v
    if draw(st.booleans()):  # structure: deep nesting somewhere, or an unknown key
        key = draw(st.sampled_from(["A", "mu", "name", "zz"]))
        d[key] = _nest(draw(number), draw(st.integers(0, 60)))
    text = json.dumps(d)
    if draw(st.booleans()):  # aliases: repeat a block through an anchor
        k = draw(st.integers(1, 8))
        text = (f"base: &b {json.dumps(d['A'])}\n" + "\n".join(
            f"{key}: {json.dumps(val)}" for key, val in d.items() if key != "A")
            + "\nA: *b\n" + "".join(f"x{i}: [*b, *b]\n" for i in range(k)))
    return text


@contextmanager
def _hang_guard(seconds: int):
    def _alarm(*_):
        raise AssertionError(f"no answer within {seconds} s (a hang)")

    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _check(text: str) -> None:
    with _hang_guard(120), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # warnings are the CLI's to collect; errors are ours
        try:
            spec = parse_spec(parse_yaml(text, "f.yaml"), "f.yaml")
            run = compute_simulate(spec, t_final=min(spec.simulation.t_final, 0.5),
                                   intersample=min(spec.simulation.intersample, 2))
            for r in run.results.values():
                assert r.x.shape[0] >= 1 and not np.any(np.isnan(r.t))
            if not spec.is_multi:
                compute_certify(spec, delta_points=4, sphere_points=6, k_max=2,
                                progress=False)
        except HomdiscError as e:
            msg = str(e)
            assert "\n" not in msg.strip() and msg


_SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                       HealthCheck.data_too_large])


@settings(max_examples=8, **_SETTINGS)
@given(specs())
def test_fuzz_specs_short(text):
    _check(text)


@pytest.mark.slow
@settings(max_examples=300, **_SETTINGS)
@given(specs())
def test_fuzz_specs_long(text):
    _check(text)
