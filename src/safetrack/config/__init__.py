"""Configuration at the edge: the scenario schema, its loaders, the start checks of eq. (17),
and the builder that turns a scenario into a :class:`~safetrack.simulator.ClosedLoop`."""

from safetrack.config.build import build, build_design, build_plant, build_world
from safetrack.config.loaders import (
    builtin_scenarios,
    load_builtin,
    load_scenario,
    parse_scenario,
)
from safetrack.config.schema import Scenario

__all__ = [
    "Scenario",
    "build",
    "build_design",
    "build_plant",
    "build_world",
    "builtin_scenarios",
    "load_builtin",
    "load_scenario",
    "parse_scenario",
]
