"""The obstacle-distance measurement d_s(g, O) of eq. (2) used by the PBF."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.governor.barrier import truncated_signed_distance
from safetrack.sensor.scan import LaserScan
from safetrack.world import Obstacles


class DistanceSensor(Protocol):
    """Senses from the robot position (a :class:`LaserScan`, or None for a known world), then
    estimates d_s at the governor position from what it sensed.

    ``distance(observation, g)`` must be 1-Lipschitz in g and never exceed the true truncated
    distance minus the footprint radius: the safety argument rests on both.
    """

    sensing_range: float
    #: What ``distance`` subtracts from the true distance at the nominal beam spacing
    #: (footprint and margins); the planner keeps that much clear of every hit.
    nominal_margin: float

    def sense(
        self, position: np.ndarray, step: int = 0, seed: int | None = None, stamp: float = 0.0
    ) -> LaserScan | None: ...

    def distance(self, observation: LaserScan | None, point: np.ndarray) -> float: ...

    def distances(self, observation: LaserScan | None, points: np.ndarray) -> np.ndarray:
        """:meth:`distance` at each row of ``points`` (n, >= 2)."""
        ...


@dataclass(frozen=True, eq=False)
class ExactDistanceSensor:
    """A perfect distance sensor on a known world: d_s of eq. (2) minus the footprint radius."""

    world: Obstacles
    sensing_range: float = 25.0
    footprint_radius: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sensing_range) and self.sensing_range > 0):
            raise InvalidParameterError(
                "sensing.sensing_range", "must be > 0", self.sensing_range, "use e.g. 25"
            )

    @property
    def nominal_margin(self) -> float:
        """The distance subtracted from the true one: the footprint radius."""
        return self.footprint_radius

    def sense(
        self, position: np.ndarray, step: int = 0, seed: int | None = None, stamp: float = 0.0
    ) -> None:
        return None

    def distance(self, observation: LaserScan | None, point: np.ndarray) -> float:
        return float(self.distances(observation, np.asarray(point, dtype=float)[None, :])[0])

    def distances(self, observation: LaserScan | None, points: np.ndarray) -> np.ndarray:
        """:meth:`distance` at each row of ``points`` (n, >= 2), vectorised."""
        points = np.asarray(points, dtype=float)
        if self.world.is_empty:
            return np.full(points.shape[0], self.sensing_range)
        d = np.asarray(self.world.signed_distance(points[:, : self.world.dimension]), dtype=float)
        return np.asarray(
            truncated_signed_distance(d - self.footprint_radius, self.sensing_range), dtype=float
        )
