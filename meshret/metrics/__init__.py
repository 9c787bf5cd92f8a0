"""Evaluation metrics (paper appendix B): joint MSE and MSE^lc, Contact Error, Penetration, plus Jitter.

Functions work on tensors; the torchmetrics classes (:class:`~.inputs.ClipMetric`) accumulate over
clips and are registered in :data:`meshret.registry.METRICS` as ``mse``, ``mse_lc``,
``contact_error``, ``penetration``, ``jitter`` and the posture metrics ``hand_cosine``, ``torso_deviation``,
``torso_deviation_max`` (:mod:`.posture`); the task's validation and ``meshret evaluate``
feed them :class:`~.inputs.MetricInputs` (:mod:`.inputs`). :mod:`.posing` poses a character (FK
joints, LBS vertices) for them.
"""

from .contact import ContactError, contact_distances, contact_error, kept_contact_share, kept_contacts_per_frame
from .inputs import DEFAULT_METRICS, ClipMetric, MetricInputs, PooledMean, build_metrics
from .jitter import Jitter, jitter
from .joints import JointMSE, LocalJointMSE, joint_mse
from .penetration import PenetrationRatio, penetration, penetration_mask, penetration_ratio, split_body
from .posing import joint_positions, pose_motion, pose_vertices, rest_pose
from .posture import HandDirectionCosine, TorsoDeviation, TorsoDeviationMax
from .winding import WindingTree, winding_number_exact

__all__ = [
    "DEFAULT_METRICS", "ClipMetric", "MetricInputs", "PooledMean", "build_metrics",
    "ContactError", "contact_distances", "contact_error", "kept_contact_share", "kept_contacts_per_frame",
    "Jitter", "jitter", "JointMSE", "LocalJointMSE", "joint_mse",
    "PenetrationRatio", "penetration", "penetration_mask", "penetration_ratio", "split_body",
    "joint_positions", "pose_motion", "pose_vertices", "rest_pose", "WindingTree", "winding_number_exact",
    "HandDirectionCosine", "TorsoDeviation", "TorsoDeviationMax",
]
