"""The optimized hot paths agree with straightforward references, and the benchmark runs.

- batch ``Dilation.lognorm`` (struct-of-arrays Newton) vs bisection with ``expm``;
- single-state ``Dilation.lognorm1`` vs the batch path, to 1e-13 relative;
- ``Sampler.consistent_u1`` (numpy-free) vs ``Sampler.consistent_u`` (batch), on the scale
  of the two terms of ũ_h = e_nᵀW_h⁻¹Q_{nh}x − e_nᵀW_h⁻¹A_h^n x (they cancel for small h);
- ``benchmarks/bench.py --quick`` writes bench.json with every section.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from homdisc_cli.schemes.sampling import Sampler
from homdisc_cli.spec.config import load_spec
from homdisc_cli.synthesis.design import design_controller

ROOT = Path(__file__).resolve().parents[1]


def _chain(n):
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def _designs():
    out = []
    for name in ("paper_si_ft", "paper_si_fxt", "paper_remark_n2", "sdp_nilpotent_rotated"):
        sp = load_spec(ROOT / "configs" / f"{name}.yaml")
        out.append((name, design_controller(**sp.design_kwargs()), sp.h))
    A, B = _chain(5)
    out.append(("chain5", design_controller(A, B, -0.5, 1.0), 0.05))
    return out


DESIGNS = _designs()
IDS = [d[0] for d in DESIGNS]


def _states(n, N=400, seed=0, lo=-3, hi=3):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((N, n))
    X /= np.linalg.norm(X, axis=1, keepdims=True)
    return X * 10.0 ** rng.uniform(lo, hi, size=(N, 1))


def _bisect(x, d, tol=1e-14):
    nx = math.sqrt(float(x @ d.P @ x))
    a, b = math.log(nx) / d.alpha, math.log(nx) / d.beta
    lo, hi = min(a, b) - 1e-9, max(a, b) + 1e-9
    for _ in range(200):
        s = 0.5 * (lo + hi)
        y = expm(-s * d.Gd) @ x
        if float(y @ d.P @ y) > 1.0:
            lo = s
        else:
            hi = s
        if hi - lo <= tol * (1 + abs(s)):
            break
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("name, d, h", DESIGNS, ids=IDS)
def test_batch_norm_vs_bisection_with_expm(name, d, h):
    X = _states(d.n, N=60, seed=1)
    s = d.dil.lognorm(X)
    ref = np.array([_bisect(x, d) for x in X])
    assert np.max(np.abs(s - ref) / (1 + np.abs(ref))) < 1e-11
    s2, y = d.dil.lognorm(X, return_projection=True)
    assert np.array_equal(s, s2)
    py = np.sqrt(np.einsum("ki,ij,kj->k", y, d.P, y))
    assert np.max(np.abs(py - 1)) < 1e-10  # ‖d(−s)x‖ = 1


@pytest.mark.parametrize("name, d, h", DESIGNS, ids=IDS)
def test_single_norm_matches_batch(name, d, h):
    X = np.vstack([_states(d.n, seed=2), _states(d.n, N=100, seed=3, lo=-250, hi=250),
                   np.eye(d.n), np.zeros((1, d.n))])
    if name == "chain5":  # extreme scales of a non-diagonal SDP G_d: moderate states only
        X = X[:400]
    sb, yb = d.dil.lognorm(X, return_projection=True)
    for x, s0, y0 in zip(X, sb, yb, strict=True):
        s1, y1 = d.dil.lognorm1(x)
        if not np.isfinite(s0):
            assert s1 == -np.inf and np.all(y1 == 0)
            continue
        assert abs(s1 - s0) <= 1e-13 * (1 + abs(s0))
        assert np.max(np.abs(y1 - y0)) <= 1e-10 * max(1.0, np.max(np.abs(y0)))


def test_norm_edge_cases():
    d = DESIGNS[0][1]
    X = np.array([[0.0, 0.0, 0.0], [1e-300, 0, 0], [0, 0, 1e300], [-1.0, 2.0, 0.0]])
    s = d.dil.lognorm(X)
    assert s[0] == -np.inf and np.all(np.isfinite(s[1:]))
    assert d.dil.lognorm(np.zeros((0, 3))).shape == (0,)
    with pytest.raises(Exception, match="NaN or inf"):
        d.dil.lognorm(np.array([[np.nan, 0, 0]]))
    with pytest.raises(Exception, match="NaN or inf"):
        d.dil.lognorm1(np.array([np.inf, 0, 0]))


@pytest.mark.parametrize("name, d, h", DESIGNS, ids=IDS)
def test_consistent_u1_matches_batch(name, d, h):
    S = Sampler(d, h)
    X = np.vstack([_states(d.n, seed=4), np.zeros((1, d.n))])
    ub = S.consistent_u(X)
    u1 = np.array([S.consistent_u1(x) for x in X])
    scale = np.abs(S.Qx(X)) @ np.abs(S.wn) + np.abs(X) @ np.abs(S.wnAhn)
    scale[scale == 0] = 1.0
    assert np.max(np.abs(u1 - ub) / scale) < 1e-12
    assert S.consistent_u1(np.zeros(d.n)) == 0.0


def test_bench_quick(tmp_path: Path):
    out = tmp_path / "bench.json"
    r = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench.py"), "--quick",
                        "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert {"norm", "control", "simulate", "certify", "design", "targets", "machine"} <= set(data)
    assert len(data["norm"]) == 2 and data["norm"][0]["speedup"] > 1
    assert all(b["max_rel_diff_vs_naive"] < 1e-8 for b in data["norm"])
    assert "| benchmark" in r.stdout and "target" in r.stdout
