"""Every exception homdisc raises on purpose (like python-control's ``exception.py``).

The CLI turns any :class:`HomdiscError` into one line on stderr and exit code 2:
``error: <file>: <field>: <reason>``. A certificate that does not hold or a diverging
simulation is not an error (it is exit code 1, reported by the command).

Hierarchy::

    HomdiscError (Exception)
    ├── SpecError (also ValueError)      bad spec / argument
    ├── DesignError (also ValueError)    the design or a scheme cannot be built
    │   └── AssumptionError              outside the certificate's assumptions
    └── OutputError                      an output location cannot be used
    FieldError (ValueError)              internal: a spec field's reason inside pydantic
"""

from __future__ import annotations

__all__ = [
    "HomdiscError",
    "MissingExtraError",
    "BudgetError",
    "CompileError",
    "SpecError",
    "DesignError",
    "AssumptionError",
    "OutputError",
    "FieldError",
]


class HomdiscError(Exception):
    """Base class: a reason the requested computation cannot be done."""


class SpecError(HomdiscError, ValueError):
    """The YAML spec (or an argument) is invalid."""


class DesignError(HomdiscError, ValueError):
    """The controller design (the design theorem, Theorem 3) failed or is inapplicable."""


class AssumptionError(DesignError):
    """The plant/design is outside the assumptions under which the certificate applies
    (Assumption 1, μ ≠ 0: the setting of the consistency theorem, Theorem 5)."""


class OutputError(HomdiscError):
    """An output location cannot be used (not a directory, not writable, ...)."""


class BudgetError(HomdiscError):
    """The request exceeds the resource limits (memory, time, output size; the message
    holds the estimate and says how to go past it: ``--allow-large``)."""


class CompileError(HomdiscError):
    """Exported C code did not compile (a bug of the generator: report it)."""


class MissingExtraError(HomdiscError):
    """An optional dependency (an extra: ``homdisc[verified]``, ``homdisc[control]``) is
    not installed."""


class FieldError(ValueError):
    """Raised inside the spec models' validators: ``reason`` about ``field`` (a dotted path
    relative to the model). Never reaches the user: :func:`homdisc_cli.spec.config.parse_spec`
    turns it into a :class:`SpecError` naming the full field path."""

    def __init__(self, field: str, reason: str):
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason
