"""Safety layers: the block between the reference and the output regulator (Fig. 1's governor).

All layers follow one protocol (:mod:`safetrack.safety.base`) and one registry
(:mod:`safetrack.safety.registry`): ``pbf`` (the paper's governor), ``moving-governor`` (a
governor with its own velocity and a stopping certificate, beyond the paper), ``unguarded`` (carrot
tracking, no guarantee), ``cbf-qp`` (a CBF-QP filter on the lidar hits) and ``nmpc`` (CasADi +
IPOPT, optional extra ``mpc``).
"""

# pbf first: the registry lists layers in registration order, the paper's governor leading.
from safetrack.safety.pbf import PbfGovernor  # isort: skip
from safetrack.safety.moving import MovingGovernor  # isort: skip
from safetrack.safety.base import (
    LayerContext,
    Observation,
    SafetyCommand,
    SafetyLayer,
    SafetyRun,
    SetsSetpoint,
)
from safetrack.safety.cbf_qp import CbfQpFilter
from safetrack.safety.nmpc import NmpcController
from safetrack.safety.registry import layer_class, layer_names, make_layer, register_layer
from safetrack.safety.unguarded import UnguardedTracking, carrot_point

#: The layer campaigns, BARN runs, fig4 and the gym shield use unless told otherwise.
DEFAULT_LAYER = MovingGovernor.name

__all__ = [
    "DEFAULT_LAYER",
    "CbfQpFilter",
    "LayerContext",
    "MovingGovernor",
    "NmpcController",
    "Observation",
    "PbfGovernor",
    "SafetyCommand",
    "SafetyLayer",
    "SafetyRun",
    "SetsSetpoint",
    "UnguardedTracking",
    "carrot_point",
    "layer_class",
    "layer_names",
    "make_layer",
    "register_layer",
]
