"""Small linear-algebra helpers of the numeric core."""

import math

import numpy as np
import pytest

from homdisc_cli.core.linalg import (
    controllability_index,
    ctrb_index,
    is_nilpotent,
    nilpotency_residual,
    norm2,
    p_opnorm,
    spd_sqrt,
)
from homdisc_cli.errors import DesignError

CHAIN = np.diag([1.0, 1.0, 1.0], 1)
B4 = np.array([[0.0], [0.0], [0.0], [1.0]])


def test_controllability_index():
    assert controllability_index(CHAIN, B4) == (4, 4)
    B2 = np.zeros((4, 2))
    B2[3, 0] = B2[1, 1] = 1.0  # two inputs: two steps suffice
    assert controllability_index(CHAIN, B2)[0] == 2
    Bu = np.array([[1.0], [0.0], [0.0], [0.0]])  # only the first state is reached
    assert controllability_index(CHAIN, Bu) == (None, 1)
    assert ctrb_index(CHAIN, Bu) is None
    # badly scaled but controllable: the relative rank test still sees rank n
    assert ctrb_index(np.diag([1e6, 1e-6], 1), np.array([[0.0], [0.0], [1e-8]])) == 3


def test_nilpotency():
    assert nilpotency_residual(CHAIN) == 0.0 and is_nilpotent(CHAIN)
    M = CHAIN.copy()
    M[3, 0] = 0.5  # A⁴ = 0.5 I: not nilpotent
    assert nilpotency_residual(M) > 0.1 and not is_nilpotent(M)
    assert is_nilpotent(CHAIN + 1e-12)  # rounded input


def test_spd_sqrt_and_opnorm():
    rng = np.random.default_rng(0)
    G = rng.normal(size=(4, 4))
    P = G @ G.T + 4 * np.eye(4)
    R, Ri = spd_sqrt(P)
    np.testing.assert_allclose(R @ R, P, rtol=1e-12)
    np.testing.assert_allclose(R @ Ri, np.eye(4), atol=1e-12)
    with pytest.raises(DesignError):
        spd_sqrt(-P)
    M = rng.normal(size=(4, 4))
    X = rng.normal(size=(2000, 4))
    ratio = np.sqrt(np.einsum("ki,ij,kj->k", X @ M.T, P, X @ M.T)
                    / np.einsum("ki,ij,kj->k", X, P, X))
    nrm = p_opnorm(M, P)
    assert ratio.max() <= nrm * (1 + 1e-12) and ratio.max() > 0.8 * nrm


@pytest.mark.parametrize("scale", [1e-300, 1e-160, 1.0, 1e160, 1e300])
def test_norm2_extremes(scale):
    v = np.array([3.0, -4.0, 0.0]) * scale
    assert norm2(v) == pytest.approx(5.0 * scale, rel=1e-15)
    X = np.array([[3.0, 4.0], [0.0, 0.0], [np.inf, 1.0]]) * scale
    r = norm2(X, axis=1)
    assert r[0] == pytest.approx(5.0 * scale, rel=1e-15) and r[1] == 0.0 and r[2] == math.inf


def test_one_rank_test_for_controllability_and_the_block_form():
    """A badly scaled but independent pair of inputs: the block-form check and the
    controllability index use the same column-scaled rank, so they agree."""
    from homdisc_cli.core.blockform import find_block_form
    from homdisc_cli.core.linalg import controllability_index, numerical_rank

    B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1e-13], [0.0, 0.0]])
    assert numerical_rank(B) == 2
    assert numerical_rank(B * np.array([1e100, 1e-100])) == 2  # column scale never matters
    assert numerical_rank(np.array([[1.0, 2.0], [2.0, 4.0]])) == 1
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    Bp = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [0.0, 1e-13]])
    assert controllability_index(A, Bp) == (2, 4)
    bf = find_block_form(A, Bp)
    assert bf is not None and sorted(bf.blocks) == [2, 2]
