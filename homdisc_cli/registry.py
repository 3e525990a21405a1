"""The names homdisc accepts, each spelled once (like scipy's ``METHODS`` table).

Every module that accepts one of these names imports it from here, and every error about
an unknown name lists the valid ones through :func:`check_name`. Importing this module
costs nothing (no numpy, no cvxpy), so the spec loader can use it.

Adding a name: add it to the table here (with its description), then implement it where
the table says (a scheme class in ``sampling`` and ``multi``, an objective in
``design.solve_lmi``, ...). ``tests/test_registry.py`` checks that every registered name
is implemented.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from .errors import HomdiscError, SpecError

__all__ = [
    "SCHEMES",
    "SCHEME_TITLES",
    "SAMPLER_SCHEMES",
    "MULTI_SCHEMES",
    "OBJECTIVES",
    "DEFAULT_OBJECTIVE",
    "NORMALIZATIONS",
    "DEFAULT_NORMALIZATION",
    "NOISE_KINDS",
    "X0_SET_KINDS",
    "DESIGN_METHODS",
    "DEFAULT_DESIGN_METHOD",
    "EXPORT_SCHEMES",
    "EXPORT_PRECISIONS",
    "check_name",
]

#: sampled-time schemes, in report order; the value is the plot title / description.
#: Implemented by ``sampling.make_scheme`` (single input) and ``schemes.multi.make_multi_scheme``.
SCHEME_TITLES: dict[str, str] = {
    "explicit": "explicit: u(x_k) held over each sample",
    "full": "full consistent scheme: n inputs per block of n samples",
    "consistent": "consistent scheme: last row of the full one, every sample",
    "semi_implicit": "semi-implicit comparator",
    "continuous": "continuous time (no sampling)",
}
SCHEMES: tuple[str, ...] = tuple(SCHEME_TITLES)
#: the schemes that need a ``sampling.Sampler`` (the discretized block W_h, M_h(r), ...)
SAMPLER_SCHEMES: tuple[str, ...] = ("full", "consistent")
#: multi-input (Assumption 2) schemes: the same names, one scheme per block
MULTI_SCHEMES: tuple[str, ...] = SCHEMES

#: schemes ``homdisc export`` generates as C (``export.codegen``), and its arithmetic
EXPORT_SCHEMES: tuple[str, ...] = ("consistent", "explicit")
EXPORT_PRECISIONS: tuple[str, ...] = ("double", "single")

#: SDP objectives of the design LMI (``design.solve_lmi``)
OBJECTIVES: tuple[str, ...] = ("max_margin", "min_cond", "feasibility")
DEFAULT_OBJECTIVE = "max_margin"
#: scalings of the LMI solution (X, Y) (``design.design_controller``)
NORMALIZATIONS: tuple[str, ...] = ("x11", "trace", "none")
DEFAULT_NORMALIZATION = "x11"

#: perturbation / measurement-noise signals (``noise.Signal``)
NOISE_KINDS: tuple[str, ...] = ("none", "uniform", "sinusoid", "gaussian")

#: simulation.x0_set kinds (Monte Carlo initial states): a box, or a ball of ‖x‖_d
X0_SET_KINDS: tuple[str, ...] = ("box", "ball")

#: how the gains are constructed: ``sdp`` = the LMI of the design theorem solved by cvxpy,
#: ``block`` = the SDP-free closed-form block construction (``design_block``)
DESIGN_METHODS: tuple[str, ...] = ("sdp", "block")
DEFAULT_DESIGN_METHOD = "sdp"


def check_name(
    name: object,
    valid: Iterable[str] | Mapping[str, object],
    what: str,
    field: str | None = None,
    error: type[HomdiscError] = SpecError,
) -> str:
    """Return ``name`` if it is one of ``valid``, else raise ``error`` listing them.

    Parameters
    ----------
    name : object
        The name given by the user.
    valid : iterable of str
        The registered names (a table of this module).
    what : str
        What the name is, for the message (``"scheme"``, ``"objective"``, ...).
    field : str, optional
        The spec field or option the name came from; prefixes the message.
    error : type, optional
        The exception class to raise (default :class:`~homdisc_cli.errors.SpecError`).

    Returns
    -------
    str
        ``name``.

    Raises
    ------
    HomdiscError
        (``error``) ``[field: ]unknown <what> '<name>'; use one of a, b, c``.
    """
    names = tuple(valid)
    if isinstance(name, str) and name in names:
        return name
    where = f"{field}: " if field else ""
    raise error(f"{where}unknown {what} {name!r}; use one of {', '.join(names)}")
