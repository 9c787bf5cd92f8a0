"""A glTF character: the skinned mesh mapped onto the canonical skeleton (turned to face +Z, :mod:`..rig`)."""

from __future__ import annotations

from pathlib import Path

from ...character import Character
from ...joint_map import map_joints
from ..arm_rest import raise_arms
from ..rig import canonical_skeleton_from_rig, face_forward, facing_direction, fold_weights
from .document import _load
from .skin import _read_skin


def read_gltf_character(path, mapping=None, name: str | None = None) -> Character:
    """A skinned glTF/GLB character mapped to the canonical skeleton (cm, Y up, facing +Z, bind pose).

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
    rig, vertices = raise_arms(rig, jmap, skin.vertices, skin.weights)  # an A-posed bind raised to the T-pose
    folded = fold_weights(skin.weights, jmap)
    folded /= folded.sum(1, keepdims=True)
    skeleton = canonical_skeleton_from_rig(rig, jmap)
    return Character(
        name=name or path.stem, vertices=face_forward(vertices, rig, jmap), faces=skin.faces,
        skeleton=skeleton, weights=folded,
        forward=facing_direction(skeleton.rest_positions.double().numpy()), rig=rig, joint_map=jmap,
        source=str(path),
    )
