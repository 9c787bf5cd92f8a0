"""Semantically consistent sensors (SCS): bone tables, layouts, ray-cast extraction, sensor FK.

Importing this package registers the built-in layouts (``paper``, ``phi_half``, ``l_half``, ``grid``,
``custom``) in :data:`meshret.registry.SENSOR_LAYOUTS`.
"""

from . import layouts  # noqa: F401  (registers the layouts)
from .bones import BONE_INDEX, BONES, Bone, bone_endpoints
from .fk import pose_sensors
from .layouts import CoordsLayout, GridLayout, SensorLayout, as_layout
from .scs import Association, SensorSet, extract_sensors

__all__ = ["BONES", "BONE_INDEX", "Bone", "bone_endpoints", "SensorLayout", "GridLayout", "CoordsLayout",
           "as_layout", "Association", "SensorSet", "extract_sensors", "pose_sensors"]
