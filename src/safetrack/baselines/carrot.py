"""Unguarded tracking: the same output regulator chasing a carrot a fixed look-ahead along the
path — what the governor prevents."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from safetrack.baselines.base import MethodCommand, carrot_point


@dataclass(frozen=True)
class UnguardedTracking:
    """Carrot look-ahead [m] along the path (default 1 m, about the regulator's settling
    distance at walking speed: the paper's gains settle in ~3 s)."""

    lookahead: float = 1.0
    name: str = "unguarded"

    def begin(self, loop: Any) -> _CarrotRun:
        return _CarrotRun(self, loop.design.system.C, loop.config.n_constrained)


class _CarrotRun:
    def __init__(self, cfg: UnguardedTracking, C: np.ndarray, m1: int) -> None:
        self.cfg = cfg
        self.C = C
        self.m1 = m1

    def step(self, t: float, x: np.ndarray, path: np.ndarray, observation: Any) -> MethodCommand:
        return MethodCommand(carrot_point(path, self.C @ x, self.cfg.lookahead, self.m1))
