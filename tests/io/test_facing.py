"""A rig that faces another axis than +Z reads as the same canonical character and motion (meshret.io.rig).

Ground truth: a canonical character and motion turned about Y by a quarter turn, as a file facing that
way stores them, must read back as the unturned ones; and a real -Z facing file (Soldier.glb) must take
a Mixamo clip with its arms where the performer's are (before, Copy raised its arms where they hung).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import meshret
from meshret.io.rig import SourceRig, canonical_pose_from_globals, canonical_skeleton_from_rig, rig_facing, rig_fk
from meshret.io.rig import facing_line, rig_locals_from_canonical
from meshret.joint_map import map_joints
from meshret.kinematics import forward_kinematics
from meshret.procedural.bodies import make_character
from meshret.rotations import rotation_6d_to_matrix
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX
from tests.conftest import shared_path


def turn_about_y(quarter: int) -> np.ndarray:
    a = quarter * np.pi / 2
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def random_motion(T: int = 6, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    rotations = rotation_6d_to_matrix(torch.randn(T, 22, 6, generator=g, dtype=torch.float64))
    root = torch.tensor([0.0, 95.0, 0.0], dtype=torch.float64)
    root = root + 20 * torch.randn(T, 3, generator=g, dtype=torch.float64)
    return rotations, root


@pytest.mark.parametrize("quarter", [0, 1, 2, 3])
def test_a_turned_rig_reads_as_the_unturned_canonical_skeleton_and_motion(quarter):
    body = make_character("average", seed=0)
    offsets = body.skeleton.offsets.double()
    F = turn_about_y(quarter)
    rest = np.tile(np.eye(4), (22, 1, 1))
    rest[:, :3, 3] = body.skeleton.rest_positions.double().numpy() @ F.T
    rig = SourceRig(CANONICAL_JOINTS, CANONICAL_PARENTS, rest, {"format": "test"})
    jmap = map_joints(CANONICAL_JOINTS, CANONICAL_PARENTS, warn=False)
    assert np.allclose(rig_facing(rig, jmap), F, atol=1e-12)
    assert facing_line(rig, jmap) == ["facing: +Z", "facing: +X in the file (read turned 90° about Y to face +Z)",
                                      "facing: -Z in the file (read turned 180° about Y to face +Z)",
                                      "facing: -X in the file (read turned 270° about Y to face +Z)"][quarter]
    skeleton = canonical_skeleton_from_rig(rig, jmap)
    assert torch.allclose(skeleton.offsets.double(), offsets, atol=1e-4)

    rotations, root = random_motion()
    glob, pos = forward_kinematics(rotations, root, offsets, CANONICAL_PARENTS)
    Ft = torch.tensor(F)
    file_tf = np.tile(np.eye(4), (rotations.shape[0], 22, 1, 1))
    file_tf[..., :3, :3] = (Ft @ glob @ Ft.T).numpy()  # the file's world transforms: the same motion, turned
    file_tf[..., :3, 3] = (pos @ Ft.T).numpy()
    local, root_back = canonical_pose_from_globals(file_tf, rig, jmap)
    assert np.abs(local - rotations.numpy()).max() < 1e-9
    assert np.abs(root_back - root.numpy()).max() < 1e-9
    # and back out: the rig's own local transforms pose it as the file did
    rig_local = rig_locals_from_canonical(rotations.numpy(), root.numpy(), offsets.numpy(), rig, jmap)
    assert np.abs(rig_fk(rig, rig_local) - file_tf).max() < 1e-9


def test_a_turned_npz_character_loads_as_the_unturned_one(tmp_path):
    body = make_character("broad", seed=1)
    F = turn_about_y(2)
    off = body.skeleton.offsets.double().numpy()
    path = tmp_path / "turned.npz"
    np.savez(path, rest_vertices=(body.vertices.double().numpy() - off[0]) @ F.T, rest_faces=body.faces.numpy(),
             skinning_weights=body.weights.numpy(), joint_names=np.array(CANONICAL_JOINTS), skeleton=off @ F.T)
    ch = meshret.load_character(path)
    assert torch.allclose(ch.skeleton.offsets, body.skeleton.offsets, atol=1e-4)
    assert (ch.vertices - body.vertices).abs().max() < 1e-3
    left = ch.rest_joints[JOINT_INDEX["LeftArm"]] - ch.rest_joints[JOINT_INDEX["RightArm"]]
    assert left[0] > 0  # its left on +X, as a +Z facing body's


@pytest.mark.shared
def test_copy_onto_a_minus_z_facing_gltf_keeps_the_performers_arms():
    """Soldier.glb faces -Z: read facing +Z, Copy of a Mixamo clip puts its upper arms where Mousey's are."""
    soldier = meshret.load_character(shared_path("gltf", "Soldier.glb"))
    assert float(soldier.forward[2]) > 0.99
    mousey = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    from meshret.io.rest_align import align_to_character
    from meshret.retarget import Retargeter

    clip = align_to_character(meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")), mousey)
    clip = clip.slice(0, 60)
    out = Retargeter.copy().retarget(clip, mousey, soldier)

    def upper_arms(ch, m):
        _, p = forward_kinematics(m.matrices(), m.root, ch.skeleton.offsets, CANONICAL_PARENTS)
        return torch.cat([torch.nn.functional.normalize(p[:, JOINT_INDEX[f"{s}ForeArm"]] - p[:, JOINT_INDEX[f"{s}Arm"]],
                                                        dim=-1) for s in ("Left", "Right")])

    cos = (upper_arms(mousey, clip) * upper_arms(soldier, out)).sum(-1)
    assert cos.min() > 0.9, float(cos.min())
