"""Sensors: what the robot measures of the obstacles (Fig. 1, "sensor")."""

from safetrack.sensor.distance import DistanceSensor, ExactDistanceSensor
from safetrack.sensor.lidar import LidarDistanceSensor, LidarParams, scan, visible_distance
from safetrack.sensor.scan import LaserScan

__all__ = [
    "DistanceSensor",
    "ExactDistanceSensor",
    "LaserScan",
    "LidarDistanceSensor",
    "LidarParams",
    "scan",
    "visible_distance",
]
