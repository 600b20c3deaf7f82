"""Planners: where the reference path r comes from (Fig. 1, "reference path")."""

from safetrack.planner.astar import astar_grid, merge_collinear
from safetrack.planner.grid_planner import GridPlanner, GridPlannerParams
from safetrack.planner.reference import FixedReference, ReferenceRun, ReferenceSource

__all__ = [
    "FixedReference",
    "GridPlanner",
    "GridPlannerParams",
    "ReferenceRun",
    "ReferenceSource",
    "astar_grid",
    "merge_collinear",
]
