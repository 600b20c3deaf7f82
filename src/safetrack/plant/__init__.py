"""Plants: the physical systems the output regulator drives (Fig. 1, "system")."""

from safetrack.plant.base import LinearPlant, OutputMaps, Plant, output_maps
from safetrack.plant.omni import (
    PAPER_GAIN,
    PAPER_LYAPUNOV,
    OmniRobotParams,
    OmniRobotPlant,
    omni_lti_system,
)

__all__ = [
    "PAPER_GAIN",
    "PAPER_LYAPUNOV",
    "LinearPlant",
    "OmniRobotParams",
    "OmniRobotPlant",
    "OutputMaps",
    "Plant",
    "omni_lti_system",
    "output_maps",
]
