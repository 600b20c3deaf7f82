"""Unguarded tracking (``unguarded``): the same output regulator chasing a carrot a fixed
look-ahead along the path — what the governor prevents. Also the carrot the CBF-QP and NMPC
baselines aim at."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from safetrack.governor import path_arc_lengths
from safetrack.governor.moving import path_carrot
from safetrack.safety.base import (
    LayerContext,
    Observation,
    SafetyCommand,
    SetsSetpoint,
    check_finite,
)
from safetrack.safety.registry import register_layer


def carrot_point(path: np.ndarray, position: np.ndarray, lookahead: float, m1: int) -> np.ndarray:
    """The path point ``lookahead`` metres of arc beyond the path point nearest ``position``
    (nearest measured in the first m1 coordinates; arc in all of them). A one-point path (the
    planner is blocked) gives that point. One implementation with the moving governor's:
    :func:`~safetrack.governor.moving.path_carrot`."""
    path = np.ascontiguousarray(path, dtype=float)
    point, _ = path_carrot(
        path, path_arc_lengths(path), np.asarray(position, dtype=float), lookahead, m1
    )
    return point


@register_layer
@dataclass(frozen=True)
class UnguardedTracking(SetsSetpoint):
    """Carrot look-ahead [m] along the path (default 1 m, about the regulator's settling
    distance at walking speed: the paper's gains settle in ~3 s)."""

    lookahead: float = 1.0
    name: ClassVar[str] = "unguarded"

    def __post_init__(self) -> None:
        check_finite(self, ("lookahead",), strictly_positive=False)

    def begin(self, context: LayerContext) -> _CarrotRun:
        return _CarrotRun(self.lookahead, context.maps.n_constrained)


class _CarrotRun:
    def __init__(self, lookahead: float, m1: int) -> None:
        self.lookahead = lookahead
        self.m1 = m1

    def step(self, observation: Observation) -> SafetyCommand:
        target = carrot_point(observation.path, observation.y, self.lookahead, self.m1)
        return SafetyCommand(target, setpoint=target)

    def report(self) -> dict[str, Any]:
        return {}
