"""Reader of the R2ET-style Mixamo character ``.npz`` files (``../shared/data/mixamo/characters``).

Keys used: ``rest_vertices`` (V×3, relative to the rest hips), ``rest_faces``, ``skinning_weights``
(V×22), ``joint_names`` (22), ``skeleton`` (22×3 local offsets; ``skeleton[0]`` is the hips' scene
offset) and ``vertex_part`` (R2ET's labels, kept as ``meta``; our part labels come from the weights).
The vertices are moved by ``skeleton[0]`` so that mesh and skeleton share one frame (feet near y = 0),
the frame the BVH clips of the same character use.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..character import Character
from ..errors import FileFormatError
from ..joint_map import map_joints
from ..skeleton import CANONICAL_JOINTS, Skeleton
from .arm_rest import raise_arms
from .rig import SourceRig, canonical_skeleton_from_rig, face_forward, fold_weights

REQUIRED = ("rest_vertices", "rest_faces", "skinning_weights", "joint_names", "skeleton")


def read_npz_character(path, mapping=None) -> Character:
    """Load an R2ET ``.npz`` character."""
    path = Path(path)
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # numpy raises several types on corrupt files
        raise FileFormatError(path, f"not a readable .npz archive ({exc})") from exc
    missing = [k for k in REQUIRED if k not in data.files]
    if missing:
        raise FileFormatError(path, f"missing keys {missing}; an R2ET character needs {list(REQUIRED)}")
    names = [str(n) for n in data["joint_names"]]
    offsets = np.asarray(data["skeleton"], dtype=np.float64)
    weights = np.asarray(data["skinning_weights"], dtype=np.float64)
    if offsets.shape != (len(names), 3) or weights.shape[1] != len(names):
        raise FileFormatError(path, f"skeleton {offsets.shape} and weights {weights.shape} do not match "
                                    f"{len(names)} joint names")
    if len(names) == len(CANONICAL_JOINTS) and names == list(CANONICAL_JOINTS):
        parents = [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 0, 10, 11, 12, 3, 14, 15, 16, 3, 18, 19, 20]
    elif "parents" in data.files:
        parents = [int(p) for p in data["parents"]]
    else:
        raise FileFormatError(path, f"joint names {names} are not the canonical 22 and no 'parents' key is present")
    skel_raw = Skeleton(names, parents, offsets)
    rest = np.tile(np.eye(4), (len(names), 1, 1))
    rest[:, :3, 3] = skel_raw.rest_positions.double().numpy()
    rig = SourceRig(names, parents, rest, {"format": "npz"})
    jmap = map_joints(names, parents, mapping, where=str(path))
    rig, vertices = raise_arms(rig, jmap, np.asarray(data["rest_vertices"], dtype=np.float64) + offsets[0],
                               weights)  # an A-posed bind raised to the T-pose (meshret.io.arm_rest)
    vertices = face_forward(vertices, rig, jmap)
    folded = fold_weights(weights, jmap)
    sums = folded.sum(1, keepdims=True)
    if np.any(np.abs(sums - 1) > 1e-3):
        folded = folded / np.clip(sums, 1e-8, None)
    return Character(
        name=path.stem, vertices=vertices, faces=np.asarray(data["rest_faces"], dtype=np.int64),
        skeleton=canonical_skeleton_from_rig(rig, jmap), weights=folded, rig=rig, joint_map=jmap, source=str(path),
    )
