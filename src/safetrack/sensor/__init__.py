"""Sensors: what the robot measures of the obstacles (Fig. 1, "sensor")."""

from safetrack.sensor.distance import DistanceSensor, ExactDistanceSensor

__all__ = ["DistanceSensor", "ExactDistanceSensor"]
