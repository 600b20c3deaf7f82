"""Mapping: the occupancy grid built from lidar scans, and map file formats (Fig. 1, "map")."""

from safetrack.mapping.occupancy import GridParams, OccupancyGrid, inflate

__all__ = ["GridParams", "OccupancyGrid", "inflate"]
