"""Evaluation metrics (paper appendix B): joint MSE and MSE^lc, Contact Error, Penetration, plus Jitter.

Functions work on tensors; the torchmetrics classes (:class:`~.inputs.ClipMetric`) accumulate over
clips and are registered in :data:`meshret.registry.METRICS` as ``mse``, ``mse_lc``,
``contact_error``, ``penetration``, ``jitter`` and the posture metrics ``hand_cosine``, ``torso_deviation``,
``torso_deviation_max`` (:mod:`.posture`); the task's validation and ``meshret evaluate``
feed them :class:`~.inputs.MetricInputs` (:mod:`.inputs`). :mod:`.posing` poses a character (FK
joints, LBS vertices) for them.

The function modules load without torchmetrics; the classes (:mod:`.accumulators`, :mod:`.joints`,
:mod:`.inputs`) are imported on first access (PEP 562), so refinement and rendering start without
it. The registry's metric loader (:data:`meshret.plugins.BUILTIN_MODULES_BY_KIND`) imports the modules that register
(:mod:`.accumulators`, :mod:`.joints`) before the first lookup.
"""

import importlib

# the function modules import no torchmetrics: loaded at once (a submodule named like one of its
# functions, ``jitter`` and ``penetration``, would otherwise shadow the function once imported)
from .contact import contact_distances, contact_error, kept_contact_share, kept_contacts_per_frame
from .jitter import jitter
from .penetration import penetration, penetration_mask, penetration_ratio, split_body
from .posing import joint_positions, pose_motion, pose_vertices, rest_pose
from .winding import WindingTree, winding_number_exact

_LAZY = {  # the torchmetrics classes and what needs them, imported on first access
    "accumulators": ("ContactError", "PenetrationRatio", "Jitter", "HandDirectionCosine", "TorsoDeviation",
                     "TorsoDeviationMax"),
    "inputs": ("DEFAULT_METRICS", "ClipMetric", "MetricInputs", "PooledMean", "build_metrics"),
    "joints": ("JointMSE", "LocalJointMSE", "joint_mse"),
}
_MODULE_OF = {name: mod for mod, names in _LAZY.items() for name in names}

__all__ = [
    "contact_distances", "contact_error", "kept_contact_share", "kept_contacts_per_frame", "jitter", "penetration",
    "penetration_mask", "penetration_ratio", "split_body", "joint_positions", "pose_motion", "pose_vertices",
    "rest_pose", "WindingTree", "winding_number_exact", *_MODULE_OF,
]


def __getattr__(name: str):
    mod = _MODULE_OF.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{mod}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_MODULE_OF))
