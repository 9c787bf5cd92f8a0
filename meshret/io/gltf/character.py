"""A glTF character: the skinned mesh mapped onto the canonical skeleton, and its facing direction."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...character import Character
from ...joint_map import map_joints
from ..rig import canonical_skeleton_from_rig, fold_weights
from .document import _load
from .skin import _read_skin


def read_gltf_character(path, mapping=None, name: str | None = None) -> Character:
    """A skinned glTF/GLB character mapped to the canonical skeleton (cm, Y up, bind pose).

    Args:
        path: ``.glb`` or ``.gltf`` (embedded, base64 or external buffers).
        mapping: optional ``{canonical: rig_name}`` dict or mapping file.
        name: character name (default: the file stem).

    Raises:
        FileFormatError: unreadable file, or no skinned mesh.
        JointMappingError: the rig cannot be mapped onto the canonical 22 joints.
    """
    path = Path(path)
    skin = _read_skin(_load(path))
    rig = skin.rig
    jmap = map_joints(rig.names, rig.parents, mapping, where=str(path))
    folded = fold_weights(skin.weights, jmap)
    folded /= folded.sum(1, keepdims=True)
    skeleton = canonical_skeleton_from_rig(rig, jmap)
    return Character(
        name=name or path.stem, vertices=skin.vertices, faces=skin.faces, skeleton=skeleton, weights=folded,
        forward=facing_direction(skeleton.rest_positions.double().numpy()), rig=rig, joint_map=jmap,
        source=str(path),
    )


def facing_direction(rest_positions: np.ndarray) -> np.ndarray:
    """Horizontal facing direction of a canonical rest pose: ``left × up`` (+Z for Mixamo, -Z for Soldier.glb).

    ``left`` is the mean of LeftUpLeg/LeftArm minus RightUpLeg/RightArm (Y up, right handed); falls back
    to +Z when it is vertical or zero.
    """
    from ...skeleton import JOINT_INDEX

    p = np.asarray(rest_positions, dtype=np.float64)
    left = (p[JOINT_INDEX["LeftUpLeg"]] + p[JOINT_INDEX["LeftArm"]] - p[JOINT_INDEX["RightUpLeg"]]
            - p[JOINT_INDEX["RightArm"]])
    f = np.cross(left, [0.0, 1.0, 0.0])
    f[1] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])
