"""Training losses, registered in LOSSES: ``rec``, ``dmi``, ``adv``, ``ef``, ``dm``; plus :class:`LossSet`.

Context keys read (``ctx`` is a plain dict):

- ``rec``: ``q_pred``, ``q_src`` (B, T, 22, 6)
- ``dmi``: ``field_src``, ``field_pred`` ({group: field with .vectors, .validity})
- ``adv``: ``disc_fake_logits`` (B,)
- ``ef``: ``q_src``, ``q_pred``
- ``dm``: ``field_src``, ``field_pred`` ({group: field with .values, .validity})
- ``penetration``: ``posed_pred``, ``sensor_parts``, ``tgt`` (issue 8's term; see :mod:`.penetration`)
- ``grid_penetration``: arm samples out of the target's distance grid (see :mod:`.grid_penetration`)
- ``contact``, ``hand_placement``, ``smooth``, ``ground_truth``: kept contacts, hand placement and smooth corrections
  (see :mod:`.placement`)
"""

from .base import PAPER_LOSSES, Loss, LossSet  # noqa: F401
from .reconstruction import ReconstructionLoss  # noqa: F401
from .interaction import DistanceMatrixLoss, DMIConsistencyLoss  # noqa: F401
from .adversarial import AdversarialLoss, discriminator_loss  # noqa: F401
from .end_effector import EndEffectorLoss, global_rotations, safe_norm  # noqa: F401
from .penetration import PenetrationLoss, penetration_penalty, proxy_signed_distance  # noqa: F401
from .grid_penetration import GridPenetrationLoss, grid_penetration_penalty  # noqa: F401
from .placement import (ContactKeepLoss, CorrectionSmoothnessLoss, GroundTruthJointLoss,  # noqa: F401
                        HandPlacementLoss)

__all__ = ["PAPER_LOSSES", "Loss", "LossSet", "ReconstructionLoss", "DMIConsistencyLoss", "DistanceMatrixLoss",
           "AdversarialLoss", "discriminator_loss", "EndEffectorLoss", "global_rotations", "safe_norm",
           "PenetrationLoss", "penetration_penalty", "proxy_signed_distance", "GridPenetrationLoss",
           "grid_penetration_penalty", "ContactKeepLoss",
           "CorrectionSmoothnessLoss", "GroundTruthJointLoss", "HandPlacementLoss"]
