"""Design of Theorem thm:hom_control (eq:Y_0G_0, eq:hom_A0, eq:LMI, eq:K) and Lemma lem:main."""

import numpy as np
import pytest
from conftest import X_FT, X_FXT, Y_FT, Y_FXT
from scipy.linalg import expm

from homdisc_cli.errors import DesignError
from homdisc_cli.schemes.sampling import Sampler, controllability_Wh, zoh
from homdisc_cli.synthesis.design import (
    OBJECTIVES,
    design_controller,
    lmi_residual,
    remark_XY,
    solve_G0_Y0,
)


def chain(n):
    A = np.diag(np.ones(n - 1), 1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B




@pytest.mark.parametrize("n", [2, 3, 4, 6])
def test_chain_G0(n):
    A, B = chain(n)
    G0, Y0, res = solve_G0_Y0(A, B)
    np.testing.assert_allclose(G0, -np.diag(np.arange(n - 1, -1, -1.0)), atol=1e-12)
    np.testing.assert_allclose(Y0, 0.0, atol=1e-12)
    assert res < 1e-12


@pytest.mark.parametrize(
    "mu, X, Y, gd",
    [(-0.25, X_FT, Y_FT, [1.5, 1.25, 1.0]), (0.25, X_FXT, Y_FXT, [0.5, 0.75, 1.0])],
)
def test_paper_examples(mu, X, Y, gd):
    """Paper's G_d (SPEC §12.3: the fixed-time G_d is diagonal) and its X, Y satisfy eq:LMI
    to print precision (4 decimals)."""
    A, B = chain(3)
    d = design_controller(A, B, mu, 1.0, X=X, Y=Y)
    np.testing.assert_allclose(d.Gd, np.diag(gd), atol=1e-14)
    np.testing.assert_allclose(d.K0, 0.0, atol=1e-14)
    assert d.assumption1 and d.n_tilde == 3 and d.source == "given"
    # residual of the printed values: entries are rounded to 1e-4
    R = (A @ np.array(X) + np.array(X) @ A.T + B @ np.array(Y) + np.array(Y).T @ B.T
         + (d.Gd @ np.array(X) + np.array(X) @ d.Gd.T))
    assert np.abs(R).max() <= 4e-4
    assert d.lmi_residual_given == pytest.approx(lmi_residual(A, B, d.Gd, 1.0, np.array(X),
                                                              np.array(Y)))
    # polished values: exact equality, and within print precision of the paper's values
    assert d.lmi_residual < 1e-13
    np.testing.assert_allclose(d.X, X, atol=2e-4)
    np.testing.assert_allclose(d.Y, Y, atol=2e-4)
    np.testing.assert_allclose(d.P, np.linalg.inv(d.X), rtol=1e-10)
    np.testing.assert_allclose(d.K, d.Y @ d.P, rtol=1e-10)
    assert d.x_min_eig > 0 and d.gdx_min_eig > 0


def test_unpolished_keeps_user_values():
    A, B = chain(3)
    d = design_controller(A, B, -0.25, 1.0, X=X_FT, Y=Y_FT, polish=False)
    np.testing.assert_array_equal(d.X, np.array(X_FT))
    assert 1e-7 < d.lmi_residual < 1e-4


@pytest.mark.parametrize("mu", [-1.0, -0.75, -0.5, -0.25, 0.1, 0.5])
@pytest.mark.parametrize("rho", [0.5, 2.0])
def test_remark_closed_form_satisfies_lmi(mu, rho):
    """Remark rem:feas: X = x11·X̃, Y satisfy eq:LMI for every mu (SPEC §12.2)."""
    A, B = chain(2)
    X, Y = remark_XY(mu, rho, x11=1.7)
    d = design_controller(A, B, mu, rho, X=X, Y=Y, polish=False, normalization="none")
    assert d.lmi_residual < 1e-14
    np.testing.assert_allclose(d.Gd, np.diag([1 - mu, 1.0]), atol=1e-15)


@pytest.mark.parametrize("objective", OBJECTIVES)
@pytest.mark.parametrize("n, mu", [(2, -1.0), (3, -0.25), (3, 0.25), (5, -0.5), (4, 0.2)])
def test_sdp_solutions_satisfy_lmi(objective, n, mu):
    A, B = chain(n)
    d = design_controller(A, B, mu, 1.0, objective=objective)
    assert d.source == "sdp"
    assert d.lmi_residual < 1e-7
    assert d.x_min_eig > 0 and d.gdx_min_eig > 0
    assert d.X[0, 0] == pytest.approx(1.0)  # default normalization x11
    # the closed-loop generator is skew in the X-metric: Ã X + X Ãᵀ = 0 (cor:hom_solution)
    At = d.Atilde
    assert np.linalg.norm(At @ d.X + d.X @ At.T) <= 1e-6 * np.linalg.norm(d.X) * np.linalg.norm(At)


def test_normalizations():
    A, B = chain(3)
    d1 = design_controller(A, B, -0.5, 1.0, normalization="trace")
    assert np.trace(d1.X) == pytest.approx(3.0)
    d2 = design_controller(A, B, -0.5, 1.0, normalization="x11")
    # same solution up to scale: K = Y X^{-1} is scale invariant
    np.testing.assert_allclose(d1.K, d2.K, rtol=1e-6)


def test_nilpotent_in_other_coordinates():
    A0, B0 = chain(3)
    T = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 2.0]])
    A, B = T @ A0 @ np.linalg.inv(T), T @ B0
    d = design_controller(A, B, -0.3, 1.5)
    assert d.assumption1
    ev = np.sort(np.linalg.eigvals(d.G0).real)
    np.testing.assert_allclose(ev, [-2.0, -1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(d.Y0, 0.0, atol=1e-10)
    # eq:hom_A0
    np.testing.assert_allclose(d.A0 @ d.Gd, (d.Gd - 0.3 * np.eye(3)) @ d.A0, atol=1e-10)
    np.testing.assert_allclose(d.Gd @ d.B, d.B, atol=1e-12)


def test_rounded_nilpotent_matrix_accepted_as_assumption1():
    A, B = chain(3)
    A = A + 1e-9 * np.array([[0, 0, 0], [0, 0, 0], [1.0, 0, 0]])
    # tiny perturbation: still controllable; eq:Y_0G_0 changes but the nilpotency test is
    # tolerant
    d = design_controller(A, B, -0.25, 1.0)
    assert d.nilpotent


def test_non_nilpotent_controllable_pair():
    """Theorem thm:hom_control holds for any controllable pair: K0 ≠ 0, A0 homogeneous."""
    A = np.array([[0.0, 1.0], [-2.0, -0.5]])
    B = np.array([[0.0], [1.0]])
    d = design_controller(A, B, -0.5, 1.0)
    assert not d.nilpotent and not d.assumption1
    assert np.abs(d.K0).max() > 0.1
    np.testing.assert_allclose(d.A0 @ d.Gd, (d.Gd - 0.5 * np.eye(2)) @ d.A0, atol=1e-10)
    assert d.lmi_residual < 1e-7


def test_multi_input_linear_equations():
    """eq:Y_0G_0 for a 2-input pair has a solution and G0 B = 0."""
    A = np.zeros((3, 3))
    A[0, 1] = 1.0
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    G0, Y0, res = solve_G0_Y0(A, B)
    assert res < 1e-10
    np.testing.assert_allclose(G0 @ B, 0.0, atol=1e-12)


def test_errors():
    A, B = chain(3)
    with pytest.raises(DesignError, match="not controllable"):
        design_controller(np.zeros((3, 3)), B, -0.25, 1.0)
    with pytest.raises(DesignError, match="mu"):
        design_controller(A, B, 0.5, 1.0)
    with pytest.raises(DesignError, match="mu"):
        design_controller(A, B, -1.5, 1.0)
    with pytest.raises(DesignError, match="rho"):
        design_controller(A, B, -0.25, 0.0)
    with pytest.raises(DesignError, match="both X and Y"):
        design_controller(A, B, -0.25, 1.0, X=X_FT)
    with pytest.raises(DesignError, match="equation \\(10\\)|positive definite"):
        design_controller(A, B, -0.25, 1.0, X=np.eye(3), Y=[[1.0, 2.0, 3.0]], polish=False)
    with pytest.raises(DesignError, match=r"do not satisfy equation \(10\)"):
        design_controller(A, B, -0.25, 1.0, X=X_FT, Y=[[1.0, 2.0, 3.0]])  # polish would hide it
    with pytest.raises(DesignError, match="objective"):
        design_controller(A, B, -0.25, 1.0, objective="nope")


# ------------------------------------------------------------- Lemma lem:main identities
@pytest.fixture(scope="module")
def ft():
    A, B = chain(3)
    return design_controller(A, B, -0.25, 1.0, X=X_FT, Y=Y_FT)


@pytest.mark.parametrize("s", [-2.0, 0.3, 1.7])
def test_lemma_main_identities(ft, s):
    """A d(s) = e^{μs} d(s) A, d(s) B = e^s B (eq:d_A_B)."""
    D = ft.dil.d(s)
    np.testing.assert_allclose(ft.A @ D, np.exp(ft.mu * s) * D @ ft.A, atol=1e-12)
    np.testing.assert_allclose(D @ ft.B, np.exp(s) * ft.B, atol=1e-12)


@pytest.mark.parametrize("h", [1e-4, 0.05, 0.7, 3.0])
def test_Wh_scaling_identity(ft, h):
    """eq:Wh: W_h = d_*(ln h) W_1 — the Sampler's inverse matches the direct inverse."""
    S = Sampler(ft, h)
    Ah, Bh = zoh(ft.A, ft.B, h)
    W = controllability_Wh(Ah, Bh)
    np.testing.assert_allclose(S.Wh_inv @ W, np.eye(3), atol=1e-9)
    A1, B1 = zoh(ft.A, ft.B, 1.0)
    np.testing.assert_allclose(expm(np.log(h) * (np.eye(3) - ft.G0)) @ controllability_Wh(A1, B1),
                               W, rtol=1e-10, atol=1e-14)
    # eq:W_inv: W_h^{-1} d_*(ln h) ∫_0^n e^{τA} dτ B = [1, ..., 1]
    _, Bn = zoh(ft.A, ft.B, 3.0)
    v = S.Wh_inv @ expm(np.log(h) * (np.eye(3) - ft.G0)) @ Bn
    np.testing.assert_allclose(v[:, 0], np.ones(3), atol=1e-9)


def test_alpha_beta_bracket_eigenvalues_of_Gd():
    """β ≤ λ_min(G_d) and α ≥ λ_max(G_d) (symmetric-part bounds).

    Lemma lem:main item 3 claims β = 1 for μ < 0; that does not hold in general — the
    paper's own n = 3 example has β ≈ 0.985 — only β ≤ 1 = λ_min(G_d) does.
    """
    A, B = chain(3)
    for mu in (-0.5, -0.25, 0.25):
        d = design_controller(A, B, mu, 1.0)
        ev = np.linalg.eigvals(d.Gd).real
        assert d.beta <= ev.min() + 1e-12 and d.alpha >= ev.max() - 1e-12
    d = design_controller(A, B, -0.25, 1.0, X=X_FT, Y=Y_FT)
    assert 0.98 < d.beta < 0.99


def test_one_mu_check_for_the_spec_and_the_library():
    """The spec loader and design_controller refuse the same μ with the same reason."""
    from homdisc_cli.core.homogeneity import mu_violation
    from homdisc_cli.errors import DesignError, SpecError
    from homdisc_cli.spec.config import parse_spec
    from homdisc_cli.synthesis.design import design_controller

    A = [[0, 1, 0], [0, 0, 1], [0, 0, 0]]
    B = [[0], [0], [1]]
    assert mu_violation(1.0 / 3.0, 3) is None and mu_violation(-1.0, 3) is None
    assert mu_violation(np.nextafter(1.0 / 3.0, 1.0), 3) is None  # rounding of 1/ñ
    for mu in (0.5, -1.5, 0.0, 1e-200):
        reason = mu_violation(mu, 3)
        assert reason
        with pytest.raises(DesignError) as lib:
            design_controller(A, B, mu, 1.0)
        with pytest.raises(SpecError) as spec:
            parse_spec({"A": A, "B": [0, 0, 1], "mu": mu, "rho": 1.0, "h": 0.1})
        assert reason in str(lib.value) and reason in str(spec.value)
