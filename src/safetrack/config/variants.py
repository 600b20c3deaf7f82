"""Scenario variants a campaign applies: the same scenario for another robot (``--robot``)."""

from __future__ import annotations

import copy
from typing import Any

from safetrack.errors import ScenarioError

#: The robots a campaign can run (``--robot``): the omni robot of the template, or the
#: differential drive with its Jackal-like defaults (2 m/s and 4 m/s² at the wheels).
ROBOTS = ("omni", "diffdrive")


def robot_variant(data: dict[str, Any], robot: str) -> dict[str, Any]:
    """A scenario written for the omni robot, for ``robot``: the differential drive replaces
    the robot section (its body sets the footprint), starts at the same pose and aims its
    output point at the goal's position."""
    if robot not in ROBOTS:
        raise ScenarioError("--robot", f"must be one of {', '.join(ROBOTS)}", robot, "")
    if robot == "omni":
        return data
    out = copy.deepcopy(data)
    out["robot"] = {"model": "diffdrive"}
    if out.get("goal") is not None:
        out["goal"] = list(out["goal"][:2])
    out.pop("initial_state", None)
    return out
