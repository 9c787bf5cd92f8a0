"""Sensor-pair fields: the DMI field and its distance-matrix ablation.

Importing this package registers ``dmi`` and ``distance_matrix`` in :data:`meshret.registry.FIELDS`.
"""

from . import distance_matrix, dmi  # noqa: F401  (register the fields)
from .base import PAPER_GROUPS, FieldValue, GroupField, GroupSelection, PairField, PairSelection
from .distance_matrix import DistanceMatrixField
from .dmi import DMIField
from .naive import naive_field

__all__ = ["PAPER_GROUPS", "FieldValue", "GroupField", "GroupSelection", "PairField", "PairSelection",
           "DMIField", "DistanceMatrixField", "naive_field"]
