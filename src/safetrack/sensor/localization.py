"""The robot's pose estimate (issue 16, item 3): the layer sees an estimated pose, not the true
one. The error (ε_x, ε_y, ε_θ) stays within ``position_error`` [m] and ``heading_error`` [rad];
the simulator drives it by a seeded process (slow drift and jumps, like AMCL) or by the worst
case (the estimate pushed away from the nearest obstacle, so the robot is nearer it than it
believes). The scan is placed in the world by the estimate. What the certificate subtracts is
derived in docs/moving_governor.md ("pose error")."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safetrack.errors import InvalidParameterError
from safetrack.sensor.scan import LaserScan

#: The drift's step per control period, as a fraction of the bound, and the mean time [s]
#: between jumps (a relocalisation to anywhere inside the bound).
DRIFT_FRACTION = 0.02
JUMP_PERIOD = 5.0


@dataclass(frozen=True)
class LocalizationParams:
    """Bounds of the pose estimate's error and how the simulator draws it."""

    position_error: float = 0.0
    heading_error: float = 0.0
    mode: str = "random"
    seed: int = 0

    def __post_init__(self) -> None:
        for key in ("position_error", "heading_error"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidParameterError(
                    f"localization.{key}",
                    "must be a finite number >= 0",
                    value,
                    "e.g. 0.05 m and 0.0175 rad (1°)",
                )
        if self.mode not in ("random", "worst"):
            raise InvalidParameterError(
                "localization.mode", "must be 'random' or 'worst'", self.mode, ""
            )

    @property
    def active(self) -> bool:
        return self.position_error > 0 or self.heading_error > 0


def next_error(
    params: LocalizationParams,
    previous: np.ndarray,
    step: int,
    dt: float,
    toward_obstacle: np.ndarray | None,
) -> np.ndarray:
    """The error (ε_x, ε_y, ε_θ) at sample ``step``: a pure function of the previous one, the
    step and the seed ("random": drift, and now and then a jump, kept inside the bounds;
    "worst": −position_error along ``toward_obstacle`` and +heading_error)."""
    ep, eh = params.position_error, params.heading_error
    if params.mode == "worst":
        out = np.array([0.0, 0.0, eh])
        if toward_obstacle is not None:
            norm = float(np.linalg.norm(toward_obstacle))
            if norm > 0:
                out[:2] = -ep * np.asarray(toward_obstacle, dtype=float) / norm
        return out
    rng = _generator(params.seed, step)
    if step == 0 or rng.random() < dt / JUMP_PERIOD:
        radius, angle = ep * math.sqrt(rng.random()), rng.uniform(0.0, 2.0 * math.pi)
        return np.array([radius * math.cos(angle), radius * math.sin(angle), rng.uniform(-eh, eh)])
    out = previous + DRIFT_FRACTION * rng.normal(size=3) * np.array([ep, ep, eh])
    norm = float(np.linalg.norm(out[:2]))
    if norm > ep:
        out[:2] *= ep / norm
    out[2] = min(max(out[2], -eh), eh)
    return out


def _generator(seed: int, step: int) -> np.random.Generator:
    """``np.random.default_rng((seed, step))``: the same stream, from the same uint32 words
    (SeedSequence takes an int below 2³² as one word) without converting the tuple."""
    if 0 <= seed < 2**32 and 0 <= step < 2**32:
        return np.random.default_rng(np.array([seed, step], dtype=np.uint32))
    return np.random.default_rng((seed, step))


def placed_scan(scan: LaserScan, origin: np.ndarray, heading_error: float) -> LaserScan:
    """The scan as the robot places it: from its estimated position, turned by its heading
    error (its ranges are what the sensor measured)."""
    return scan.moved_to(np.array([origin[0], origin[1], scan.pose[2] + heading_error]))
