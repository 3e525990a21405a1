"""The registry of names, the exception hierarchy and the one block-form check."""

from __future__ import annotations

import numpy as np
import pytest

from homdisc_cli import errors, registry
from homdisc_cli.core.blockform import TOL, block_form_violation
from homdisc_cli.errors import DesignError, HomdiscError, SpecError
from homdisc_cli.spec.config import parse_spec
from homdisc_cli.synthesis.multi import check_assumption2, design_blocks


def test_every_registered_scheme_is_implemented():
    from homdisc_cli.schemes import sampling

    assert set(sampling._CLASSES) == set(registry.SCHEMES)
    assert set(registry.SCHEME_TITLES) == set(registry.SCHEMES)
    assert set(registry.SAMPLER_SCHEMES) <= set(registry.SCHEMES)


def test_unknown_names_list_the_valid_ones():
    from homdisc_cli.schemes.sampling import make_scheme
    from homdisc_cli.simulation.noise import Signal
    from homdisc_cli.synthesis.design import design_controller

    A, B = np.diag([1.0], 1), np.array([[0.0], [1.0]])
    with pytest.raises(DesignError) as ei:
        make_scheme("implicit", None, 0.1)
    assert "unknown scheme 'implicit'" in str(ei.value)
    assert ", ".join(registry.SCHEMES) in str(ei.value)
    with pytest.raises(DesignError, match="design.normalization: unknown normalization 'x'; "
                       "use one of x11, trace, none"):
        design_controller(A, B, -0.5, 1.0, normalization="x")
    with pytest.raises(DesignError, match="unknown objective 'y'; use one of max_margin"):
        design_controller(A, B, -0.5, 1.0, objective="y")
    with pytest.raises(SpecError, match="noise.kind: unknown kind 'pink'; use one of none"):
        Signal("pink")
    # a registry name that is not a str is refused as well
    with pytest.raises(SpecError, match="unknown scheme 3"):
        registry.check_name(3, registry.SCHEMES, "scheme")


def test_exceptions_live_in_errors_and_are_value_errors():
    import importlib

    from homdisc_cli.output import outdir as output
    from homdisc_cli.spec import config

    # `homdisc_cli.certificate` is the API function; the module is reached by its full name
    certify = importlib.import_module("homdisc_cli.certificate")
    assert issubclass(SpecError, ValueError) and issubclass(DesignError, ValueError)
    assert issubclass(SpecError, HomdiscError) and issubclass(DesignError, HomdiscError)
    assert certify.AssumptionError is errors.AssumptionError
    assert output.OutputError is errors.OutputError
    assert config.FieldError is errors.FieldError


# --- one block-form check: config and multi agree --------------------------------------


def _cascade(a30: float) -> tuple[np.ndarray, np.ndarray]:
    A = np.zeros((5, 5))
    A[0, 1] = A[1, 2] = A[3, 4] = 1.0
    A[0, 3] = 1.0
    A[3, 0] = a30  # below diagonal block 1
    B = np.zeros((5, 2))
    B[2, 0] = B[4, 1] = 1.0
    return A, B


def _spec(A, B) -> dict:
    return {"name": "c", "A": A.tolist(), "B": B.tolist(), "blocks": [3, 2],
            "mu": [-0.25, -1.0], "rho": [1.0, 2.0], "h": 0.05,
            "simulation": {"x0": [1.0, -1.0, 0.0, 1.0, 0.0], "t_final": 1.0}}


def test_rounding_noise_below_a_block_is_accepted_by_config_and_multi():
    """A[3,0] = 1e-17 (rounding noise of a computed cascade): both the spec loader and the
    library accept the block form (it used to be refused by the loader's exact test, with a
    message telling the user to transform a plant already in block form)."""
    A, B = _cascade(1e-17)
    assert block_form_violation(A, B, [3, 2]) is None
    spec = parse_spec(_spec(A, B))
    assert spec.is_multi
    (A1, _), (A2, _) = check_assumption2(A, B, [3, 2])
    np.testing.assert_array_equal(A1, np.diag([1.0, 1.0], 1))
    md = design_blocks(**spec.multi_design_kwargs())
    assert md.blocks == [3, 2]


@pytest.mark.parametrize("a30", [1e-3, 100 * TOL])
def test_a_real_coupling_is_refused_by_both_with_the_same_reason(a30):
    A, B = _cascade(a30)
    field, reason = block_form_violation(A, B, [3, 2])
    assert field == "A" and "below diagonal block 1" in reason and "A[3][0]" in reason
    with pytest.raises(SpecError) as e_multi:
        check_assumption2(A, B, [3, 2])
    with pytest.raises(SpecError) as e_spec:
        parse_spec(_spec(A, B))
    assert f"A: {reason}" in str(e_multi.value)
    assert f"A: {reason}" in str(e_spec.value)


def test_export_names_are_implemented():
    from homdisc_cli.export import codegen

    assert set(registry.EXPORT_SCHEMES) <= set(registry.SCHEMES)
    assert codegen.EXPORT_SCHEMES is registry.EXPORT_SCHEMES
    assert set(codegen.PRECISIONS) == {"double", "single"}


# --- the Scheme protocol ---------------------------------------------------------------


def test_every_scheme_implements_the_protocol():
    from conftest import CONFIGS

    from homdisc_cli.schemes.multi import make_multi_scheme
    from homdisc_cli.schemes.protocol import ExactFlowScheme, Scheme
    from homdisc_cli.schemes.sampling import make_scheme
    from homdisc_cli.spec.config import load_spec
    from homdisc_cli.synthesis.design import design_controller

    d = design_controller(np.diag([1.0, 1.0], 1), np.array([[0.0], [0.0], [1.0]]), -0.5, 1.0)
    md = design_blocks(**load_spec(CONFIGS / "paper_cascade.yaml").multi_design_kwargs())
    for name in registry.SCHEMES:
        for s, n, m in ((make_scheme(name, d, 0.1), 3, 1),
                        (make_multi_scheme(name, md, 0.1), 5, 2)):
            assert isinstance(s, Scheme) and s.name == name and s.h == 0.1
            assert s.stateful == (name == "full")
            assert isinstance(s, ExactFlowScheme) == s.exact_flow == (name == "continuous")
            s.reset()
            x = np.linspace(1.0, 2.0, n)
            assert np.asarray(s.control(x)).shape == (m,)
            if not s.stateful:
                u = np.asarray(s.batch(np.stack([x, 2 * x])))
                assert u.shape == (2, m)
                s.reset()
                np.testing.assert_allclose(u[0], s.control(x), rtol=1e-12, atol=1e-15)


def test_every_public_exception_is_defined_in_errors():
    """ARCHITECTURE.md: every exception lives in errors.py (private control-flow signals of
    one module, named with a leading underscore, excepted)."""
    import importlib
    import inspect
    import pkgutil

    import homdisc_cli

    bad = []
    for info in pkgutil.walk_packages(homdisc_cli.__path__, "homdisc_cli."):
        if info.name.endswith("__main__"):
            continue
        mod = importlib.import_module(info.name)
        for name, cls in inspect.getmembers(mod, inspect.isclass):
            if (cls.__module__ == mod.__name__ and issubclass(cls, Exception)
                    and not name.startswith("_") and mod.__name__ != "homdisc_cli.errors"):
                bad.append(f"{mod.__name__}.{name}")
    assert not bad, f"exceptions outside errors.py: {bad}"


def test_core_misuse_is_a_homdisc_error_not_an_internal_one():
    """A library misuse raises an exception of errors.py with a reason (the CLI's exit 2),
    never a bare ValueError (which the CLI would report as an internal error)."""
    from types import SimpleNamespace

    from homdisc_cli.core.flow import Flow
    from homdisc_cli.errors import DesignError

    with pytest.raises(DesignError, match="mu"):
        Flow(SimpleNamespace(mu=0))
