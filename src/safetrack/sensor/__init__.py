"""Sensors: what the robot measures of the obstacles (Fig. 1, "sensor")."""

from safetrack.sensor.distance import DistanceSensor, ExactDistanceSensor
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams, Scan, scan, visible_distance

__all__ = [
    "DistanceSensor",
    "ExactDistanceSensor",
    "LidarDistanceSensor",
    "LidarParams",
    "Scan",
    "scan",
    "visible_distance",
]
