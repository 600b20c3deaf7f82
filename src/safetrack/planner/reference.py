"""Reference path sources: a fixed polyline, or a planner that replans on a growing map."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.sensor.scan import LaserScan


class ReferenceRun(Protocol):
    """One run's reference: the path r (N, m) to use at time t, given the governor and scan.

    ``status`` is "tracking", "fixed", "planning" or "blocked" (no path to the goal on the map).
    """

    goal: np.ndarray
    status: str

    def update(self, t: float, g: np.ndarray, observation: LaserScan | None) -> np.ndarray: ...

    def report(self) -> dict[str, Any]:
        """Counters for the run summary (e.g. replans)."""
        ...

    def arrays(self) -> dict[str, np.ndarray]:
        """Arrays for the run record (e.g. the final map and every plan)."""
        ...


class ReferenceSource(Protocol):
    """Configuration of a reference; ``begin()`` makes the (possibly stateful) run object."""

    def begin(self) -> ReferenceRun: ...


def validate_path(path: Any, n_outputs: int, field: str = "path") -> np.ndarray:
    """A reference polyline as a finite (N >= 2, m) float array, or an error naming ``field``."""
    try:
        arr = np.array(path, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(field, "must be a list of waypoints", path, "") from exc
    if arr.ndim != 2 or arr.shape[1] != n_outputs:
        raise InvalidParameterError(
            field,
            f"must be a list of waypoints with {n_outputs} coordinates each",
            arr.shape,
            f"give [[{', '.join(['…'] * n_outputs)}], ...]",
        )
    if arr.shape[0] < 2:
        raise InvalidParameterError(
            field, f"needs at least 2 waypoints, has {arr.shape[0]}", None, "add the goal"
        )
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(field, "has NaN or infinite entries", None, "")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class FixedReference:
    """A reference path given in advance (Problem 1)."""

    path: np.ndarray

    @property
    def goal(self) -> np.ndarray:
        return self.path[-1]

    @property
    def status(self) -> str:
        return "fixed"

    def begin(self) -> FixedReference:
        return self

    def update(self, t: float, g: np.ndarray, observation: LaserScan | None) -> np.ndarray:
        return self.path

    def report(self) -> dict[str, Any]:
        return {}

    def arrays(self) -> dict[str, np.ndarray]:
        return {}
