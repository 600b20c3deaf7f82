"""What a baseline safety layer gives the simulator each control period."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from safetrack.governor import path_arc_lengths


@dataclass(frozen=True)
class MethodCommand:
    """The set point the regulator tracks this period and, optionally, an input held over the
    period (a sampled controller); without it the regulator (5) acts continuously."""

    g_ref: np.ndarray
    u_held: np.ndarray | None = None


class MethodRun(Protocol):
    def step(
        self, t: float, x: np.ndarray, path: np.ndarray, observation: Any
    ) -> MethodCommand: ...


class Method(Protocol):
    """A safety layer configuration; ``begin(loop)`` makes the per-run object."""

    name: str

    def begin(self, loop: Any) -> MethodRun: ...


def carrot_point(path: np.ndarray, position: np.ndarray, lookahead: float, m1: int) -> np.ndarray:
    """The path point ``lookahead`` metres of arc beyond the path point nearest ``position``
    (nearest measured in the first m1 coordinates). A one-point path (the planner is blocked)
    gives that point."""
    if len(path) < 2:
        return path[0].copy()
    a, b = path[:-1], path[1:]
    d = b - a
    rel = position[:m1] - a[:, :m1]
    len2 = np.einsum("ij,ij->i", d[:, :m1], d[:, :m1])
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.where(len2 > 0, np.einsum("ij,ij->i", rel, d[:, :m1]) / len2, 0.0), 0, 1)
    foot = a[:, :m1] + t[:, None] * d[:, :m1]
    i = int(np.argmin(np.linalg.norm(foot - position[:m1], axis=1)))
    arc = path_arc_lengths(path)
    target = arc[i] + t[i] * (arc[i + 1] - arc[i]) + lookahead
    if target >= arc[-1]:
        return path[-1].copy()
    j = int(np.searchsorted(arc, target, side="right")) - 1
    u = (target - arc[j]) / (arc[j + 1] - arc[j])
    return path[j] + u * (path[j + 1] - path[j])
