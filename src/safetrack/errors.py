"""Exception classes: every bad input ends in one of these, naming the field, value and fix."""

from __future__ import annotations

import math


class SafetrackError(Exception):
    """Base class of all errors raised by safetrack on bad input or impossible requests."""


class InvalidParameterError(SafetrackError, ValueError):
    """A parameter has the wrong shape, type or value.

    The message has the form ``"<field>: <problem> (got <value>); <fix>"``.
    """

    def __init__(self, field: str, problem: str, value: object = None, fix: str = "") -> None:
        self.field = field
        self.problem = problem
        self.value = value
        self.fix = fix
        msg = f"{field}: {problem}"
        if value is not None:
            msg += f" (got {_short(value)})"
        if fix:
            msg += f"; {fix}"
        super().__init__(msg)

    def __reduce__(self) -> tuple[object, ...]:
        # Picklable, so that errors cross process boundaries (audit workers).
        return (type(self), (self.field, self.problem, self.value, self.fix))


class AssumptionViolatedError(InvalidParameterError):
    """Assumption 1 of the paper (stabilisability, rank condition (7)) does not hold."""


class DesignError(InvalidParameterError):
    """A controller design quantity (K, P, X, U) is invalid, e.g. A + BK not Hurwitz."""


class PathOutsideSafeZoneError(SafetrackError):
    """No point of the reference path lies in the local safe zone (Def. 5 undefined)."""


class ScenarioError(InvalidParameterError):
    """A scenario file or scenario object is invalid."""


class MapFormatError(InvalidParameterError):
    """A map file is missing, unreadable or corrupt."""


def _short(value: object, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_nonnegative(
    key: str,
    value: float,
    unit: str = "",
    fix: str = "",
    error: type[InvalidParameterError] = InvalidParameterError,
) -> None:
    """Raise ``error`` naming ``key`` unless ``value`` is a finite number >= 0 (``unit``, e.g.
    "s", shown in the message)."""
    if not (math.isfinite(value) and value >= 0):
        message = "must be a finite number >= 0" + (f" [{unit}]" if unit else "")
        raise error(key, message, value, fix)
