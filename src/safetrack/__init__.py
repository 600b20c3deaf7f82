"""safetrack: safe output tracking with a governor-parameterized barrier function.

Implements Li & Atanasov, "Governor-parameterized barrier function for safe output tracking
with locally sensed constraints" (Automatica). The packages follow the paper's Fig. 1:
:mod:`~safetrack.plant` (system), :mod:`~safetrack.sensor`, :mod:`~safetrack.mapping`,
:mod:`~safetrack.planner`, :mod:`~safetrack.governor`, :mod:`~safetrack.regulator`, wired by
:mod:`~safetrack.simulator`, in the obstacles of :mod:`~safetrack.world`;
:mod:`~safetrack.regulator.design` and :mod:`~safetrack.governor.barrier` hold the equations of
§3–4, :mod:`~safetrack.safety` the safety layers. At the edges: :mod:`~safetrack.config`
(scenarios), :mod:`~safetrack.campaigns` (audit, bench, BARN), :mod:`~safetrack.io` (files),
:mod:`~safetrack.cli` and :mod:`~safetrack.gym`.
"""

from safetrack.errors import SafetrackError
from safetrack.governor import GovernorParams, local_projected_goal
from safetrack.governor.barrier import (
    constrained_coordinates,
    local_safe_zone_radius,
    lyapunov_value,
    parameterized_barrier,
    truncated_signed_distance,
)
from safetrack.regulator.design import RegulatorDesign, design_output_regulator, lipschitz_constant
from safetrack.regulator.system import LTISystem

__version__ = "0.1.0"

__all__ = [
    "GovernorParams",
    "LTISystem",
    "RegulatorDesign",
    "SafetrackError",
    "constrained_coordinates",
    "design_output_regulator",
    "lipschitz_constant",
    "local_projected_goal",
    "local_safe_zone_radius",
    "lyapunov_value",
    "parameterized_barrier",
    "truncated_signed_distance",
]
