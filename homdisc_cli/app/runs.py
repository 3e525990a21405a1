"""Typed results of the app layer's stages (``design``, ``certify``, ``simulate``).

``app_design.run_design``, ``app_certify.run_certify`` and ``app_simulate.run_simulate``
return one of these; the CLI prints them and ``homdisc batch`` turns them into its report
rows, both without knowing the layout of the JSON dicts. Every run has

- ``name``: the spec's name;
- ``summary``: the JSON-ready dict the stage writes (``gains.json``, ``certificate.json``,
  ``summary.json``);
- ``exit_code``: 0 ok, 1 the stage's checked property does not hold (the certificate, or a
  divergence with ``fail_on_divergence``); a stage that cannot run raises instead;
- ``files``: the output files written (empty when nothing was written);
- ``wall_time_s``;
- :meth:`StageRun.report_fields` (the columns of the batch report) and
  :attr:`StageRun.failure` (why ``exit_code`` is 1, in words).

A run unpacks as ``summary, exit_code = run`` (the form these functions returned before
they returned runs).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

__all__ = ["StageRun", "DesignRun", "CertifyRun", "SimulateRun", "TuneRun", "ExportRun",
           "EXIT_OK", "EXIT_FAILED", "EXIT_ERROR", "EXIT_INTERNAL"]

# the exit codes of every command (and of a batch case)
EXIT_OK = 0
EXIT_FAILED = 1  # the stage ran, the property it checks does not hold
EXIT_ERROR = 2  # bad input or usage: the stage could not run
EXIT_INTERNAL = 3  # a bug in homdisc (an unexpected exception); please report


@dataclass
class StageRun:
    """What one stage computed (see the module docstring).

    Parameters
    ----------
    name : str
        The spec's name.
    summary : dict
        The JSON-ready dict the stage writes.
    wall_time_s : float
        Wall time of the computation.
    files : list of str
        Output files written (empty when none).
    """

    name: str
    summary: dict[str, Any]
    wall_time_s: float = 0.0
    files: list[str] = field(default_factory=list)

    @property
    def exit_code(self) -> int:
        """0 ok, 1 the stage's checked property does not hold."""
        return EXIT_OK

    @property
    def failure(self) -> str | None:
        """Why :attr:`exit_code` is 1 (None when it is 0)."""
        return None

    def report_fields(self) -> dict[str, Any]:
        """The fields of the batch report row this stage fills.

        Returns
        -------
        dict
        """
        return {}

    def __iter__(self) -> Iterator[Any]:
        return iter((self.summary, self.exit_code))


@dataclass
class DesignRun(StageRun):
    """``design``: ``summary`` is the gains dict (``gains.json``).

    Parameters
    ----------
    design : Design or MultiDesign or None
        The design object (None when not kept).
    """

    design: Any = None

    @property
    def gains(self) -> dict[str, Any]:
        """The gains dict (same as ``summary``)."""
        return self.summary

    def report_fields(self) -> dict[str, Any]:
        return {"lmi_residual": self.summary.get("lmi_residual")}


def _one_or_list(values: list[Any]) -> Any:
    return values[0] if len(values) == 1 else values


@dataclass
class CertifyRun(StageRun):
    """``certify``: ``summary`` is the certificate dict (``certificate.json``).

    Parameters
    ----------
    certs : list
        The ``certify.Certificate`` objects (one, or one per block).
    labels : list of str
        File-name suffixes: ``""`` for a single-input spec, ``"_block<i>"`` per block.
    options : dict
        The grid options used.
    verified : list or None
        With ``certify --verified``: one ``VerifiedReport`` per block (the ball-arithmetic
        proof of the k* = 1 condition); None otherwise.
    """

    certs: list = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    options: dict[str, Any] = field(default_factory=dict)
    verified: list | None = None

    @property
    def certificate(self) -> dict[str, Any]:
        """The certificate dict (same as ``summary``)."""
        return self.summary

    @property
    def holds(self) -> bool:
        """Whether the condition of the consistency theorem holds on the grid."""
        return bool(self.summary.get("holds"))

    @property
    def proven(self) -> bool | None:
        """With ``verified``: whether every block's condition is proven (else None)."""
        return None if self.verified is None else all(r.proven for r in self.verified)

    @property
    def exit_code(self) -> int:
        ok = self.holds if self.verified is None else self.proven
        return EXIT_OK if ok else EXIT_FAILED

    @property
    def failure(self) -> str | None:
        if not self.exit_code:
            return None
        if self.verified is not None and self.holds:
            return f"consistency condition not proven (verdict: {self.summary.get('verdict')})"
        return f"certificate does not hold (verdict: {self.summary.get('verdict')})"

    @property
    def parts(self) -> list[dict[str, Any]]:
        """The per-block certificate dicts (the certificate itself for a single input)."""
        blocks = self.summary.get("blocks") if self.summary.get("multi_input") else None
        return list(blocks) if blocks else [self.summary]

    def report_fields(self) -> dict[str, Any]:
        """``verdict``, ``holds`` and, per block (one value for a single input), ``k_star``,
        ``kstar_margin`` (normalized), ``kstar_worst``, ``k1_holds``, ``r_star``."""
        parts = self.parts
        kstar = [p.get("kstar") or {} for p in parts]
        return {
            "verdict": self.summary.get("verdict"),
            "holds": self.holds,
            "k_star": _one_or_list([k.get("found") for k in kstar]),
            "kstar_margin": _one_or_list([k.get("margin") for k in kstar]),
            "kstar_worst": _one_or_list([k.get("worst") for k in kstar]),
            "k1_holds": _one_or_list([(p.get("k1") or {}).get("holds") for p in parts]),
            "r_star": _one_or_list([p.get("r_star") for p in parts]),
            "certificate_reused": self.summary.get("certificate_reused"),
        }


@dataclass
class SimulateRun(StageRun):
    """``simulate``: ``summary`` is ``summary.json``.

    Parameters
    ----------
    h : float
        Sampling period.
    t_final : float
        Horizon simulated.
    results : dict
        ``{scheme: simulate.SimResult}``.
    hnorms : dict
        ``{scheme: ‖x(t_k)‖_d}`` (single input only).
    warnings : list of str
        Warnings of the run (also in ``summary["warnings"]``).
    title : str
        Title of the comparison figure.
    fail_on_divergence : bool
        Whether a divergence makes :attr:`exit_code` 1.
    runs : dict
        ``{scheme: montecarlo.RunsResult}`` of a Monte Carlo study (``--runs N`` with
        N > 1; empty otherwise).
    """

    h: float = 0.0
    t_final: float = 0.0
    results: dict[str, Any] = field(default_factory=dict)
    hnorms: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    title: str = ""
    fail_on_divergence: bool = False
    runs: dict[str, Any] = field(default_factory=dict)

    @property
    def diverged(self) -> dict[str, bool]:
        """``{scheme: diverged}``."""
        return {s: bool(m.get("diverged")) for s, m in self.summary.get("schemes", {}).items()}

    @property
    def any_diverged(self) -> bool:
        """Whether some scheme diverged."""
        return any(self.diverged.values())

    @property
    def exit_code(self) -> int:
        return EXIT_FAILED if (self.fail_on_divergence and self.any_diverged) else EXIT_OK

    @property
    def failure(self) -> str | None:
        if not self.exit_code:
            return None
        return "divergence: " + ", ".join(s for s, d in self.diverged.items() if d)

    def report_fields(self) -> dict[str, Any]:
        """``settling_time``, ``residual_amplitude``, ``max_input`` and ``diverged`` per
        scheme."""
        schemes = self.summary.get("schemes", {})
        return {
            "settling_time": {s: m.get("settling_time") for s, m in schemes.items()},
            "residual_amplitude": {s: m.get("residual_amplitude") for s, m in schemes.items()},
            "max_input": {s: m.get("max_input") for s, m in schemes.items()},
            "diverged": self.diverged,
        }


@dataclass
class TuneRun(StageRun):
    """``tune``: ``summary`` is the final ``certificate.json`` with its ``tune`` section.

    Parameters
    ----------
    certify_run : CertifyRun or None
        The full-grid certificate of the tuned design.
    """

    certify_run: Any = None

    @property
    def holds(self) -> bool:
        return bool(self.summary.get("holds"))

    @property
    def exit_code(self) -> int:
        return EXIT_OK if self.holds else EXIT_FAILED

    @property
    def failure(self) -> str | None:
        return None if self.holds else "tune: no certified design found"

    def report_fields(self) -> dict[str, Any]:
        """``tuned_holds``, ``tuned_k_star``, ``tuned_mu``, ``tuned_rho`` (prefixed: a batch
        case that also runs ``certify`` keeps the spec's own certificate fields)."""
        cf = self.certify_run.report_fields() if self.certify_run is not None else {}
        blocks = (self.summary.get("tune") or {}).get("blocks") or []
        return {
            "tuned_holds": self.holds,
            "tuned_k_star": cf.get("k_star"),
            "tuned_mu": _one_or_list([b.get("mu") for b in blocks]) if blocks else None,
            "tuned_rho": _one_or_list([b.get("rho") for b in blocks]) if blocks else None,
        }


@dataclass
class ExportRun(StageRun):
    """``export``: ``summary`` is the export summary (files, entry point, ``verify``).

    Parameters
    ----------
    generated : export.codegen.Generated
        The C files (name -> text).
    tables : export.tables.PlantTables
        The numbers written into the C tables.
    verify : export.verify.VerifyReport or None
        With ``--verify``: the compiled code against the Python reference.
    """

    generated: Any = None
    tables: Any = None
    verify: Any = None

    @property
    def exit_code(self) -> int:
        v = self.verify
        return EXIT_FAILED if (v is not None and not v.skipped and not v.passed) else EXIT_OK

    @property
    def failure(self) -> str | None:
        return "export --verify: the C code does not match the reference" \
            if self.exit_code else None

    def report_fields(self) -> dict[str, Any]:
        v = self.summary.get("verify") or {}
        return {"export_verified": None if not v else bool(v.get("passed"))}
