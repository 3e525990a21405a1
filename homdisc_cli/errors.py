"""Exceptions raised by the numeric core and the spec loader.

The CLI turns any :class:`HomdiscError` into one line on stderr and exit code 2.
"""


class HomdiscError(Exception):
    """Base class: a reason the requested computation cannot be done."""


class SpecError(HomdiscError):
    """The YAML spec (or an argument) is invalid."""


class DesignError(HomdiscError):
    """The controller design (Theorem thm:hom_control) failed or is inapplicable."""
