"""The Python API at the package top: ``homdisc_cli.load_spec``, ``design``, ``certify``,
``simulate``.

Each takes what the command line takes (a spec file, a directory written by
``homdisc design``, a dict, or a loaded :class:`~homdisc_cli.spec.models.Spec`), computes
without writing anything, and returns objects with the numbers and a ``.plot()``.
The command line is a thin layer over the same application functions.

Example
-------
>>> import homdisc_cli as hd
>>> spec = hd.load_spec("configs/paper_si_ft.yaml")
>>> runs = hd.simulate(spec, schemes=["explicit", "consistent"])
>>> runs["consistent"].metrics["settling_time"]
4.65
>>> fig = runs.plot(overlay=True)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..core import constants as _C
from ..errors import SpecError

__all__ = [
    "load_spec",
    "design",
    "certify",
    "simulate",
    "SimulationResult",
    "Simulations",
    "CertifyResult",
]


# ----------------------------------------------------------------------------- spec


def load_spec(source: Any, overrides: Sequence[str] | Mapping[str, Any] | None = None):
    """Load and validate a spec.

    Parameters
    ----------
    source : str, Path, dict or Spec
        A YAML spec file; a directory written by ``homdisc design`` (its ``frozen.yaml``,
        the spec with the designed X, Y filled in, is read); a dict with the spec's keys;
        or an already loaded spec (returned as is, or re-validated with ``overrides``).
    overrides : sequence of "dotted.key=value" strings, or mapping, optional
        Changes applied on top of the file and validated like it, e.g.
        ``["simulation.t_final=20", "h=0.01"]`` or ``{"simulation.x0": [1, 0, 0]}``.
        Values given as strings are read as YAML scalars or lists.

    Returns
    -------
    Spec
        The validated spec (``spec.source`` is the file read, ``spec.sha256`` the hash of
        its bytes).

    Raises
    ------
    SpecError
        One line ``<file>: <field>: <reason>`` for anything invalid.
    """
    from ..spec import config

    if isinstance(source, config.Spec):
        if not overrides:
            return source
        from ..spec.overrides import apply_overrides

        data = source.model_dump(mode="json", exclude_unset=True)
        data = apply_overrides(data, overrides, source.source)
        spec = config.parse_spec(data, source=source.source, default_name=source.name)
        spec._sha256 = source.sha256
        spec._overrides = [*source.overrides, *_as_list(overrides)]
        return spec
    if isinstance(source, Mapping):
        data = dict(source)
        if overrides:
            from ..spec.overrides import apply_overrides

            data = apply_overrides(data, overrides, "<spec>")
        spec = config.parse_spec(data, source="<spec>", default_name=str(data.get("name",
                                                                              "spec")))
        spec._overrides = _as_list(overrides)
        return spec
    return config.load_spec(Path(source), overrides=overrides)


def _as_list(overrides) -> list[str]:
    if not overrides:
        return []
    if isinstance(overrides, Mapping):
        return [f"{k}={v}" for k, v in overrides.items()]
    return [str(o) for o in overrides]


def spec_of_design(design: Any, h: float | None = None, x0: Any = None,
                   t_final: float | None = None, name: str = "design") -> dict[str, Any]:
    """A spec dict that reproduces a single-input design (its A, B, μ, ρ and the solution
    X, Y of the linear matrix inequality (10)), so that :func:`certify` and
    :func:`simulate` can take a ``Design`` object.

    Parameters
    ----------
    design : Design
        A single-input design (:func:`design`, :func:`homdisc_cli.design_controller`).
    h : float, optional
        Sampling period; default ĥ = 1/(|μ|ρn), the time unit of the certificate (the
        certificate itself does not depend on h; h only places x0 under ``at_h``).
    x0 : array_like, optional
        Initial state (adds a ``simulation`` section with ``t_final``).
    t_final : float, optional
        Horizon (with ``x0``).
    name : str, optional
        The spec's name.

    Returns
    -------
    dict

    Raises
    ------
    SpecError
        A multi-input design (give its spec instead), or x0 without t_final.
    """
    if hasattr(design, "designs"):
        raise SpecError("a multi-input design object cannot be turned into a spec: give "
                        "the spec (or the directory written by `homdisc design`) instead")
    mu, rho, n = float(design.mu), float(design.rho), int(design.n)
    data: dict[str, Any] = {
        "name": name, "A": np.asarray(design.A).tolist(), "B": np.asarray(design.B).tolist(),
        "mu": mu, "rho": rho,
        "h": float(h) if h is not None else 1.0 / (abs(mu) * rho * n),
        "design": {"X": np.asarray(design.X).tolist(), "Y": np.asarray(design.Y).tolist()},
    }
    if x0 is not None or t_final is not None:
        if x0 is None or t_final is None:
            raise SpecError("x0 and t_final: give both to simulate a design object")
        data["simulation"] = {"x0": np.asarray(x0, dtype=float).reshape(-1).tolist(),
                              "t_final": float(t_final)}
    return data


def _is_design(obj: Any) -> bool:
    from ..synthesis.design import Design
    from ..synthesis.multi import MultiDesign

    return isinstance(obj, (Design, MultiDesign))


def _spec(spec: Any, gains: Any = None):
    if _is_design(spec):
        spec = spec_of_design(spec)
    s = load_spec(spec)
    if gains is not None:
        from ..spec.frozen import apply_gains

        s = apply_gains(s, gains)
    return s


# ----------------------------------------------------------------------------- design


def design(spec: Any, B: Any = None, *, mu: float | None = None, rho: float | None = None,
           X: Any = None, Y: Any = None, objective: str | None = None,
           normalization: str = "x11"):
    """Design the homogeneous controller (Theorem 3 of the paper).

    Parameters
    ----------
    spec : spec file, design directory, dict, Spec, matrix A, or state-space object
        What to design for. With a matrix A, give ``B``, ``mu`` and ``rho``; a
        state-space object (anything with ``.A`` and ``.B``, such as a python-control
        ``StateSpace``) needs only ``mu`` and ``rho``.
    B : array_like, optional
        Input matrix, when ``spec`` is the matrix A.
    mu, rho : float, optional
        Homogeneity degree μ ∈ [−1, 1/ñ], μ ≠ 0, and convergence rate ρ > 0 (plant
        form only).
    X, Y : array_like, optional
        A given solution of the linear matrix inequality (plant form only): no SDP is
        solved, the residual is still checked.
    objective, normalization : str, optional
        SDP objective (max_margin, min_cond, feasibility) and scale of the solution
        (x11, trace, none) (plant form only).

    Returns
    -------
    Design or MultiDesign
        ``G0, Gd, K0, K, P, X, Y, alpha, beta, lmi_residual``; ``.to_dict()`` gives the
        keys of ``gains.json``. A multi-input spec gives a ``MultiDesign`` with one
        ``Design`` per block in ``.designs``.

    Examples
    --------
    >>> import numpy as np, homdisc_cli as hd
    >>> A = np.diag([1.0, 1.0], 1)
    >>> d = hd.design(A, [0, 0, 1], mu=-0.25, rho=1.0)
    >>> np.diag(d.Gd).tolist()
    [1.5, 1.25, 1.0]
    """
    from ..spec import config

    plant = not isinstance(spec, (str, Path, Mapping, config.Spec))
    if plant:
        from ..core.linalg import state_space
        from ..synthesis.design import design_controller

        A_, B_ = state_space(spec, B)
        return design_controller(A_, B_, mu=mu, rho=rho, X=X, Y=Y, objective=objective,
                                 normalization=normalization)
    from .design import design_of

    return design_of(load_spec(spec))


# ----------------------------------------------------------------------------- certify


class CertifyResult:
    """The certificate of a spec (Theorem 5 and Remark 3 of the paper).

    Attributes
    ----------
    holds : bool
        True when the consistency condition holds on the grid and at the points refined
        off it (evidence, not a proof).
    verdict : str
        The one-sentence verdict of ``certificate.json``.
    kstar : int or None (list for a multi-input spec, one per block)
        The smallest k with max ‖Θ_k(δ,v)v‖_d < 1 on the grid (None: none up to k_max).
    worst : float or None (list per block)
        max ‖Θ_{k*}(δ,v)v‖_d over the grid and the refined points (below 1 when it holds).
    margin : float or None (list per block)
        The normalized margin: min (1 − ‖Θ_{k*}(δ,v)v‖_d)/δ (k* = 1: min λ_min(Δ(δ))/δ),
        which does not depend on the grid's smallest δ.
    refined : dict or None (list per block)
        ``{k, worst, delta, v}``: the largest ‖Θ_k v‖_d found by local maximization off
        the grid.
    certificate : dict
        The content of ``certificate.json``.
    certs : list of Certificate
        The numeric certificates (one, or one per block), with the δ grid, λ_min(Δ(δ))
        and the worst ‖Θ_k(δ,v)v‖_d per k.
    """

    #: figure names accepted by :meth:`plot` (the file stems of ``homdisc certify``)
    PLOTS = ("lambda_min", "theta_worst", "kstar_ratio")

    def __init__(self, run: Any):
        self._run = run
        self.certificate: dict[str, Any] = run.certificate
        self.certs = run.certs
        self.name = run.name

    @property
    def parts(self) -> list[dict[str, Any]]:
        """The per-block certificate dicts (one for a single-input spec)."""
        c = self.certificate
        return list(c["blocks"]) if c.get("multi_input") else [c]

    def _kstar_field(self, key: str) -> Any:
        vals = [(p.get("kstar") or {}).get(key) for p in self.parts]
        return vals[0] if len(vals) == 1 else vals

    @property
    def holds(self) -> bool:
        return bool(self.certificate.get("holds"))

    @property
    def verdict(self) -> str:
        return str(self.certificate.get("verdict"))

    @property
    def kstar(self) -> Any:
        return self._kstar_field("found")

    @property
    def worst(self) -> Any:
        return self._kstar_field("worst")

    @property
    def margin(self) -> Any:
        return self._kstar_field("margin")

    @property
    def refined(self) -> Any:
        return self._kstar_field("refined")

    def plot(self, which: str = "lambda_min", block: int = 0):
        """A matplotlib Figure, as the file of ``homdisc certify`` with the same stem.

        Parameters
        ----------
        which : str
            ``lambda_min`` (the k* = 1 test, λ_min(Δ(δ))) or ``theta_worst`` (worst
            ‖Θ_k(δ,v)v‖_d per k; ``theta`` is accepted too); for a plant whose A is not
            nilpotent ``kstar_ratio`` (worst ‖y_k‖_d/‖y_0‖_d per k against ‖y_0‖_d), the
            only figure of that certificate.
        block : int
            The block of a multi-input spec.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from ..output.certify_plots import lambda_min_figure, theta_figure
        from ..registry import check_name

        which = "theta_worst" if which == "theta" else which
        check_name(which, self.PLOTS, "figure", field="which")
        cert = self.certs[block]
        if self.certificate.get("plant") == "general" or which == "kstar_ratio":
            if self.certificate.get("plant") != "general":
                raise SpecError("which: kstar_ratio is the figure of a plant whose A is not "
                                 "nilpotent; use lambda_min or theta_worst")
            from ..output.certify_plots import ratio_figure

            return ratio_figure(cert, self.name)
        part = self.parts[block]
        at_h = part.get("at_h") or {}
        h, xd = at_h.get("h"), at_h.get("x0_delta")
        if which == "lambda_min":
            return lambda_min_figure(cert, self.name, h, xd)
        return theta_figure(cert, self.name, h, xd)

    def __repr__(self) -> str:
        return (f"CertifyResult({self.name!r}, holds={self.holds}, kstar={self.kstar}, "
                f"worst={self.worst}, margin={self.margin})")


def certify(spec: Any, *, gains: Any = None, delta_points: int | None = None,
            sphere_points: int | None = None, k_max: int | None = None,
            seed: int | None = None, progress: bool = False,
            h: float | None = None) -> CertifyResult:
    """Certify the consistent discretization of a spec (Theorem 5 of the paper).

    A certified design is consistent for every sampling period h > 0: by homogeneity a
    state with ‖x‖_d = r sampled with period h behaves like a unit state sampled with
    h·r^μ, so the grid δ ∈ (0, r*] of steps δĥ covers all h at once; the spec's h only
    decides which states each δ stands for (``certificate["at_h"]``).

    Parameters
    ----------
    spec : spec file, design directory, dict, Spec or Design
        A ``Design`` object (single input) is certified as it is (see
        :func:`spec_of_design`; the spec's h is then ĥ unless ``h`` is given).
    gains : path to a gains.json, optional
        Use this frozen design (checked against the spec's A, B, μ, ρ and the LMI).
    h : float, optional
        Sampling period for a ``Design`` object (only places x0 under ``at_h``).
    delta_points, sphere_points, k_max, seed : int, optional
        Override the spec's ``certify:`` section.
    progress : bool
        Show a progress bar on a terminal.

    Returns
    -------
    CertifyResult
    """
    from .certify import compute_certify

    if _is_design(spec):
        spec = spec_of_design(spec, h=h)
    s = _spec(spec, gains)
    run = compute_certify(s, delta_points, sphere_points, k_max, seed, progress)
    return CertifyResult(run)


# ----------------------------------------------------------------------------- simulate


class SimulationResult:
    """One simulated scheme.

    Attributes
    ----------
    scheme : str
    t : ndarray, shape (K+1,)
        Sample times t_k = k h (s).
    x : ndarray, shape (K+1, n)
        States at the samples.
    u : ndarray, shape (K+1, m)
        u[k] is the input held on [t_k, t_{k+1}) (the last row repeats the last input).
    hnorm : ndarray or None
        ‖x_k‖_d (single-input specs).
    metrics : dict
        settling_time, final_norm, max_norm, residual_amplitude, diverged, diverged_at,
        time_to_unit_ball (first t_k with ‖x_k‖_d ≤ 1), ...
    theory : dict
        What Theorem 3 promises the continuous loop from x0 (settling time T(x0) for
        μ < 0; time to enter ‖x‖_d ≤ 1 and its bound 1/(ρμ) for μ > 0).
    runs : RunsResult or None
        The Monte Carlo runs of this scheme (``simulate(..., runs=N)``), else None.
    """

    def __init__(self, res: Any, hnorm: np.ndarray | None, metrics: dict, theory: dict,
                 title: str = "", settle_tol: float = _C.SETTLE_TOL):
        self.raw = res
        self.scheme = res.name
        self.t = res.t
        self.x = res.x
        self.u = res.u_rows()
        self.hnorm = hnorm
        self.metrics = metrics
        self.theory = theory
        self._title = title
        self._tol = settle_tol
        self.runs = None

    def plot(self):
        """A matplotlib Figure in the paper's layout (states, control, norms)."""
        from ..output.plotting import comparison_figure

        hn = None if self.hnorm is None else {self.scheme: self.hnorm}
        return comparison_figure([self.raw], self._title, hn, settle_tol=self._tol)

    def __repr__(self) -> str:
        return (f"SimulationResult({self.scheme!r}, steps={len(self.t) - 1}, "
                f"settling_time={self.metrics.get('settling_time')})")


class Simulations(dict):
    """Mapping scheme name -> :class:`SimulationResult`, with the whole ``summary``
    (the content of ``summary.json``) and ``plot(overlay=False)``."""

    summary: dict[str, Any]

    def plot(self, overlay: bool = False):
        """All schemes in one Figure: one column each, or, with ``overlay``, on shared
        axes.

        Parameters
        ----------
        overlay : bool, optional
            All schemes on shared axes instead of one column each.
        """
        from ..output.plotting import comparison_figure, overlay_figure

        results = [r.raw for r in self.values()]
        hn = {k: r.hnorm for k, r in self.items() if r.hnorm is not None} or None
        tol = float(self.summary.get("settle_tol", _C.SETTLE_TOL))
        if overlay:
            return overlay_figure(results, self._title, hn, settle_tol=tol)
        return comparison_figure(results, self._title, hn, settle_tol=tol)


def simulate(spec: Any, schemes: str | Sequence[str] | None = None, *, gains: Any = None,
             t_final: float | None = None, intersample: int | None = None,
             overrides: Sequence[str] | Mapping[str, Any] | None = None,
             runs: int | None = None, h: float | None = None, x0: Any = None):
    """Simulate the sampled-time schemes of a spec.

    Parameters
    ----------
    spec : spec file, design directory, dict, Spec or Design
        Needs a ``simulation:`` section (x0, t_final); a ``Design`` object needs ``h``,
        ``x0`` and ``t_final``.
    schemes : str or list of str, optional
        One scheme name (explicit, full, consistent, semi_implicit, continuous), a list,
        or a comma list "explicit,consistent"; default: the spec's simulation.schemes.
    gains : path to a gains.json, optional
        Use this frozen design (checked against the spec's A, B, μ, ρ and the LMI).
    t_final : float, optional
        Horizon in seconds (overrides simulation.t_final).
    intersample : int, optional
        Exact points recorded inside each sample.
    overrides : optional
        Dotted overrides, as for :func:`load_spec` (e.g. ``["simulation.x0=[2, 0, 0]"]``).
    runs : int, optional
        A Monte Carlo study of N runs (overrides ``simulation.runs``): each result's
        ``.runs`` is then a :class:`homdisc_cli.simulation.montecarlo.RunsResult` (per-run metrics,
        ``bands()``, ``distribution(key)``), and ``.summary["runs"]`` holds the
        percentiles.
    h : float, optional
        Sampling period (a ``Design`` object only).
    x0 : array_like, optional
        Initial state (a ``Design`` object only).

    Returns
    -------
    SimulationResult or Simulations
        One result when a single scheme was given as a string, else a mapping scheme ->
        result (``.summary`` holds ``summary.json``).

    Examples
    --------
    >>> import homdisc_cli as hd
    >>> r = hd.simulate("configs/paper_si_ft.yaml", "consistent")
    >>> r.metrics["settling_time"]
    4.65
    """
    from .simulate import compute_simulate

    if _is_design(spec):
        if h is None:
            raise SpecError("h: give the sampling period to simulate a design object")
        spec = spec_of_design(spec, h=h, x0=x0, t_final=t_final)
    s = _spec(load_spec(spec, overrides) if overrides else spec, gains)
    single = isinstance(schemes, str) and "," not in schemes
    names = _names(schemes)
    run = compute_simulate(s, schemes=names, intersample=intersample, t_final=t_final,
                           runs=runs)
    summary = run.summary
    tol = float(summary.get("settle_tol", _C.SETTLE_TOL))
    out = Simulations()
    for nm, res in run.results.items():
        out[nm] = SimulationResult(res, run.hnorms.get(nm), summary["schemes"][nm],
                                   summary.get("theory", {}), run.title, tol)
        out[nm].runs = run.runs.get(nm)
    out.summary = summary
    out._title = run.title
    if single:
        return out[names[0]]
    return out


def _names(schemes) -> list[str] | None:
    if schemes is None:
        return None
    if isinstance(schemes, str):
        schemes = [schemes]
    out: list[str] = []
    for s in schemes:
        out.extend(p.strip() for p in str(s).split(",") if p.strip())
    return out
