"""The real-robot profile (issue 16, item 6): ``--realistic`` on run, audit, barn and bench,
``realistic: true`` in a scenario. One documented set of the terms a real robot has, each
entering the certificate as a derived term (docs/realistic.md); every value can be overridden
(``--set`` after the profile, or the scenario's own key). The BARN rules stay the challenge's.
"""

from __future__ import annotations

import copy
import math
from typing import Any

#: A 2-D safety lidar like the BARN Jackal's Hokuyo UST-10LX: 270° at 0.25° (1081 beams),
#: 40 Hz sweeping for its whole period, 25 ms from stamp to use, σ = 1 cm of range noise
#: bounded at 3σ, and 1 m of free space round the start (its unseen sector is not free: the
#: robot must know where it stands; BARN's start has 1.9 m, the audit's 1.3 m).
SENSING: tuple[tuple[str, Any], ...] = (
    ("sensing.fov_deg", 270.0),
    ("sensing.n_beams", 1081),
    ("sensing.scan_rate", 40.0),
    ("sensing.latency", 0.025),
    ("sensing.sweep_time", 0.025),
    ("sensing.noise_std", 0.01),
    ("sensing.noise_k", 3.0),
    ("sensing.start_clearance", 1.0),
)

#: A regulator stiff enough to hold the robot on its governor under what follows: per axis
#: k_p = 9, k_d = 5 (ω_n = 3 rad/s, ζ = 0.83; the paper's k_p = 2.553 lets a 1.7 m/s² error
#: carry the robot 0.8 m off, a stiffer one answers the pose error with more force), P from
#: the Lyapunov equation with Q = I.
STIFF_GAIN = [[-9.0, -5.0, 0, 0, 0, 0], [0, 0, -9.0, -5.0, 0, 0], [0, 0, 0, 0, -9.0, -5.0]]

#: The robot: pose error 5 cm / 1°, a 20 ms control delay, the input gain of a mass known to
#: ±20 % (the simulated robot 20 % heavier than believed) and a 0.2 m/s² push (a 2° slope).
ROBOT: tuple[tuple[str, Any], ...] = (
    ("controller.K", STIFF_GAIN),
    ("controller.P", "lyapunov"),
    ("controller.Q", [[1.0 if i == j else 0.0 for j in range(6)] for i in range(6)]),
    ("localization.position_error", 0.05),
    ("localization.heading_error", math.radians(1.0)),
    ("robot.control_delay", 0.02),
    ("robot.input_gain", [0.83, 1.25]),
    ("robot.mismatch.mass", 0.2),
    ("robot.disturbance", 0.2),
)


#: The differential drive's share of the robot terms: the control delay. Its certificate takes
#: a push too, but a push that keeps turning can swing the resting body about its held output
#: point past what the scans have seen (2 of the 50 BARN worlds: docs/diffdrive.md), and pose
#: error at 5 cm / 1° costs more than its wheels have; the input-gain range it refuses.
DIFFDRIVE_ROBOT: tuple[tuple[str, Any], ...] = (("robot.control_delay", 0.02),)


def realistic_overrides(robot: str = "omni") -> tuple[tuple[str, Any], ...]:
    """The profile's settings for a robot model: all of them for the omni robot; for the
    differential drive the sensing terms and the control delay (docs/realistic.md says why not
    the rest)."""
    return SENSING + (ROBOT if robot == "omni" else DIFFDRIVE_ROBOT)


def _pick(*keys: str) -> tuple[tuple[str, Any], ...]:
    table = dict(SENSING + ROBOT)
    return tuple((k, table[k]) for k in keys)


#: The profile's terms one at a time (name -> overrides), for the benchmarks that price them
#: (benchmarks/price_of_terms.py, benchmarks/robustness.py --method moving-governor).
TERMS: dict[str, tuple[tuple[str, Any], ...]] = {
    "270° field of view (1081 beams, 1 m known at the start)": _pick(
        "sensing.fov_deg", "sensing.n_beams", "sensing.start_clearance"
    ),
    "40 Hz, 25 ms latency": _pick("sensing.scan_rate", "sensing.latency"),
    "40 Hz, beams swept over the 25 ms period": _pick("sensing.scan_rate", "sensing.sweep_time"),
    "range noise σ = 1 cm (3σ margin)": _pick("sensing.noise_std", "sensing.noise_k"),
    "pose error 5 cm / 1°": _pick("localization.position_error", "localization.heading_error"),
    "control delay 20 ms": _pick("robot.control_delay"),
    "input gain [0.83, 1.25], robot 20 % heavier": _pick("robot.input_gain", "robot.mismatch.mass"),
    "disturbance 0.2 m/s² toward the nearest obstacle": _pick("robot.disturbance"),
    "the profile's regulator (k_p = 9, k_d = 5)": _pick(
        "controller.K", "controller.P", "controller.Q"
    ),
}


def _set(data: dict[str, Any], key: str, value: Any, keep: bool) -> None:
    node = data
    parts = key.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            return
    if keep and parts[-1] in node:
        return
    node[parts[-1]] = copy.deepcopy(value)


def with_realistic(data: dict[str, Any], keep_given: bool) -> dict[str, Any]:
    """``data`` (a scenario mapping) with the profile applied for its robot; ``keep_given``
    leaves the keys the mapping sets alone (a scenario's ``realistic: true``), otherwise the
    profile replaces them (``--realistic``, before ``--set``). A lidar is made of any sensing."""
    out = copy.deepcopy(data)
    out.pop("realistic", None)
    robot = (out.get("robot") or {}).get("model", "omni")
    sensing = out.setdefault("sensing", {})
    if sensing.get("type", "exact") != "lidar":
        sensing.clear()
        sensing.update({"type": "lidar", "gap_margin": True})
    for key, value in realistic_overrides(robot):
        _set(out, key, value, keep_given)
    return out
