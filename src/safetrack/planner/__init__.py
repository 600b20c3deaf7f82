"""Planners: where the reference path r comes from (Fig. 1, "reference path")."""

from safetrack.planner.reference import FixedReference, ReferenceSource

__all__ = ["FixedReference", "ReferenceSource"]
