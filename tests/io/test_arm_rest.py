"""A rig bound with lowered arms (an A-pose) reads as the T-posed one (meshret.io.arm_rest).

Ground truth: a canonical body with exactly horizontal arms (the T-pose) and the same body whose arm
subtrees are turned down by a known angle about the shoulder joints (the A-pose a file would store),
with a motion's world transforms as that file would hold them. Read, the A-posed rig must give the
T-posed skeleton and the same canonical motion; written and read again, the same motion.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import meshret
from meshret.io.arm_rest import arm_rest_line, arm_rest_turns, straighten_rig
from meshret.io.bvh import read_bvh_motion, write_bvh_motion
from meshret.io.rig import SourceRig, canonical_pose_from_globals, canonical_skeleton_from_rig, rig_fk
from meshret.io.rig import rig_locals_from_canonical
from meshret.joint_map import map_joints
from meshret.kinematics import forward_kinematics
from meshret.motion import Motion
from meshret.procedural.bodies import make_character
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX
from tests.conftest import shared_path
from tests.io.test_facing import random_motion

ARM_CHAINS = {"Left": ("LeftArm", "LeftForeArm", "LeftHand"), "Right": ("RightArm", "RightForeArm", "RightHand")}


def turn_about_z(degrees: float) -> np.ndarray:
    a = np.radians(degrees)
    return np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0.0, 0.0, 1.0]])


def t_posed_rest(body) -> np.ndarray:
    """(22, 3) the body's rest joints with each arm chain made exactly horizontal (at its shoulder's height)."""
    p = body.skeleton.rest_positions.double().numpy().copy()
    for chain in ARM_CHAINS.values():
        for name in chain[1:]:
            p[JOINT_INDEX[name], 1] = p[JOINT_INDEX[chain[0]], 1]
    return p


def lowered(rest_t: np.ndarray, degrees: float) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The A-posed rest (22, 3): each arm chain turned down by ``degrees`` about its upper-arm joint;
    and per canonical arm-chain joint the turn D (3, 3) from the T bone directions to the A ones."""
    rest_a = rest_t.copy()
    turns = {}
    for side, chain in ARM_CHAINS.items():
        D = turn_about_z(-degrees if side == "Left" else degrees)  # +X down for the left, -X down for the right
        pivot = rest_t[JOINT_INDEX[chain[0]]]
        for name in chain:
            rest_a[JOINT_INDEX[name]] = pivot + D @ (rest_t[JOINT_INDEX[name]] - pivot)
            turns[JOINT_INDEX[name]] = D
    return rest_a, turns


def rig_of(rest_positions: np.ndarray, fmt: str = "test") -> SourceRig:
    rest = np.tile(np.eye(4), (22, 1, 1))
    rest[:, :3, 3] = rest_positions
    return SourceRig(CANONICAL_JOINTS, CANONICAL_PARENTS, rest, {"format": fmt})


def file_transforms(rotations: torch.Tensor, root: torch.Tensor, offsets_t: np.ndarray,
                    turns: dict[int, np.ndarray]) -> np.ndarray:
    """(T, 22, 4, 4) the world transforms an A-posed file holds for the canonical (T-relative) motion:
    the same joint positions, and rotations ``G_T · D⁻¹`` on the lowered arm chains (identity rest rotations)."""
    glob, pos = forward_kinematics(rotations, root, torch.tensor(offsets_t), CANONICAL_PARENTS)
    out = np.tile(np.eye(4), (rotations.shape[0], 22, 1, 1))
    out[..., :3, :3] = glob.numpy()
    for c, D in turns.items():
        out[:, c, :3, :3] = out[:, c, :3, :3] @ D.T
    out[..., :3, 3] = pos.numpy()
    return out


@pytest.mark.parametrize("degrees", [35.0, -25.0])
def test_an_a_posed_rig_reads_as_the_t_posed_skeleton_and_motion(degrees):
    """Arms lowered 35° (or raised 25°): the T skeleton, the same canonical motion, and the file's transforms back."""
    body = make_character("average", seed=0)
    rest_t = t_posed_rest(body)
    rest_a, turns = lowered(rest_t, degrees)
    rig = rig_of(rest_a)
    jmap = map_joints(CANONICAL_JOINTS, CANONICAL_PARENTS, warn=False)
    found = arm_rest_turns(rig, jmap)
    assert sorted(found) == [JOINT_INDEX["LeftArm"], JOINT_INDEX["RightArm"]]
    straight = straighten_rig(rig, found)
    assert arm_rest_line(straight) == f"rest: arms raised to the T-pose (LeftArm {abs(degrees):.1f}°, RightArm " \
                                      f"{abs(degrees):.1f}°)"
    offsets_t = rest_t - np.vstack([np.zeros(3), rest_t[list(CANONICAL_PARENTS[1:])]])
    skeleton = canonical_skeleton_from_rig(straight, jmap)
    assert np.abs(skeleton.offsets.double().numpy() - offsets_t).max() < 1e-4  # float32 skeleton

    rotations, root = random_motion()
    file_tf = file_transforms(rotations, root, offsets_t, turns)
    local, root_back = canonical_pose_from_globals(file_tf, straight, jmap)
    assert np.abs(local - rotations.numpy()).max() < 1e-9
    assert np.abs(root_back - root.numpy()).max() < 1e-9
    rig_local = rig_locals_from_canonical(rotations.numpy(), root.numpy(), offsets_t, straight, jmap)
    assert np.abs(rig_fk(straight, rig_local) - file_tf).max() < 1e-9
    # read against the file's own (lowered) rest instead, the arms come out turned by the difference
    wrong, _ = canonical_pose_from_globals(file_tf, rig, jmap)
    assert np.abs(wrong - rotations.numpy()).max() > 0.3


def test_a_t_posed_rig_is_left_as_it_is():
    body = make_character("average", seed=0)
    rig = rig_of(body.skeleton.rest_positions.double().numpy())
    jmap = map_joints(CANONICAL_JOINTS, CANONICAL_PARENTS, warn=False)
    assert arm_rest_turns(rig, jmap) == {} and straighten_rig(rig, {}) is rig
    rest_a, _ = lowered(t_posed_rest(body), 12.0)  # within the 15° limit: left alone
    assert arm_rest_turns(rig_of(rest_a), jmap) == {}


def test_an_a_posed_npz_character_loads_with_its_arms_raised(tmp_path):
    """The mesh is re-bound: vertices bound wholly to an arm (or not at all) come back exactly, blended ones close."""
    body = make_character("average", seed=0)
    rest_t = t_posed_rest(body)
    rest_a, turns = lowered(rest_t, 35.0)
    W = body.weights.double().numpy()
    V = body.vertices.double().numpy()
    # the T body re-posed by the same linear blend skinning the reader undoes: arm shares turned about the shoulders
    Va = V.copy()
    for side, chain in ARM_CHAINS.items():
        share = W[:, [JOINT_INDEX[n] for n in chain]].sum(1, keepdims=True)
        pivot = rest_t[JOINT_INDEX[chain[0]]]
        Va += share * ((V - pivot) @ turns[JOINT_INDEX[chain[0]]].T + pivot - V)
    off_a = rest_a - np.vstack([np.zeros(3), rest_a[list(CANONICAL_PARENTS[1:])]])
    path = tmp_path / "a_pose.npz"
    np.savez(path, rest_vertices=Va - off_a[0], rest_faces=body.faces.numpy(), skinning_weights=W,
             joint_names=np.array(CANONICAL_JOINTS), skeleton=off_a)
    ch = meshret.load_character(path)
    assert np.abs(ch.rest_joints.double().numpy() - rest_t).max() < 1e-4
    err = (ch.vertices.double() - torch.tensor(V)).norm(dim=-1).numpy()
    arm = W[:, [JOINT_INDEX[n] for c in ARM_CHAINS.values() for n in c]].sum(1)
    pure = (arm < 1e-9) | (arm > 1 - 1e-9)
    assert pure.sum() > 0.5 * len(V) and err[pure].max() < 1e-3
    # a blended vertex is off by at most share·(1 - share) of its turn there and back (|D - I|² ~ 0.37 at 35°)
    scale = np.linalg.norm(V - rest_t[JOINT_INDEX["LeftArm"]], axis=1).clip(max=30.0)
    assert (err <= arm * (1 - arm) * 0.4 * scale + 1e-3).all()
    assert "raised" in arm_rest_line(ch.rig)


def test_a_bvh_with_an_a_posed_rest_reads_the_same_motion_and_writes_it_back(tmp_path):
    body = make_character("average", seed=0)
    rest_t = t_posed_rest(body)
    rest_a, turns = lowered(rest_t, 35.0)
    offsets_t = rest_t - np.vstack([np.zeros(3), rest_t[list(CANONICAL_PARENTS[1:])]])
    rotations, root = random_motion(T=5, seed=3)
    file_tf = file_transforms(rotations, root, offsets_t, turns)
    rig = rig_of(rest_a)
    # the file's own local transforms (identity rest rotations: local rotation = parent world⁻¹ · world)
    local = np.empty_like(file_tf)
    for j, p in enumerate(CANONICAL_PARENTS):
        local[:, j] = file_tf[:, j] if p < 0 else np.linalg.inv(file_tf[:, p]) @ file_tf[:, j]
    from meshret.io.bvh.writer import write_bvh

    write_bvh(tmp_path / "a_pose.bvh", rig, local, 30.0)
    m = read_bvh_motion(tmp_path / "a_pose.bvh")
    assert "raised" in arm_rest_line(m.rig)
    assert np.abs(m.skeleton.offsets.double().numpy() - offsets_t).max() < 1e-3
    assert (m.matrices().double() - rotations).abs().max() < 1e-4  # the file's 6 decimals
    write_bvh_motion(tmp_path / "back.bvh", m, m.skeleton.offsets, m.rig, m.joint_map)
    back = read_bvh_motion(tmp_path / "back.bvh")
    assert (back.matrices().double() - rotations).abs().max() < 1e-4
    assert (back.root.double() - root).abs().max() < 1e-3


@pytest.mark.shared
def test_the_shared_t_posed_characters_are_not_touched():
    for name in ("Mousey", "Sporty_Granny", "Mutant", "Goblin_D_Shareyko", "Warrok_W_Kurniawan"):
        ch = meshret.load_character(shared_path("mixamo", "characters", f"{name}.npz"))
        assert arm_rest_turns(ch.rig, ch.joint_map) == {} and arm_rest_line(ch.rig).startswith("rest: T-pose"), name


def _upper_arm_cosine(source, clip, target, out) -> torch.Tensor:
    def upper_arms(ch, m):
        _, p = forward_kinematics(m.matrices(), m.root, ch.skeleton.offsets, CANONICAL_PARENTS)
        return torch.cat([torch.nn.functional.normalize(p[:, JOINT_INDEX[f"{s}ForeArm"]] - p[:, JOINT_INDEX[f"{s}Arm"]],
                                                        dim=-1) for s in ("Left", "Right")])
    return (upper_arms(source, clip) * upper_arms(target, out)).sum(-1)


def test_copy_onto_an_a_posed_character_keeps_the_performers_arms(tmp_path):
    """Copy from a T-posed body onto the same body bound in an A-pose keeps the upper arms' directions."""
    from meshret.retarget import Retargeter

    body = make_character("average", seed=0)
    rest_t = t_posed_rest(body)
    rest_a, _ = lowered(rest_t, 35.0)
    off_a = rest_a - np.vstack([np.zeros(3), rest_a[list(CANONICAL_PARENTS[1:])]])
    path = tmp_path / "a_pose.npz"
    np.savez(path, rest_vertices=body.vertices.double().numpy() - off_a[0], rest_faces=body.faces.numpy(),
             skinning_weights=body.weights.double().numpy(), joint_names=np.array(CANONICAL_JOINTS), skeleton=off_a)
    target = meshret.load_character(path)
    rotations, root = random_motion(T=8, seed=5)
    clip = Motion(root.float(), rotations.float(), fps=30.0)
    source = make_character("average", seed=0)
    out = Retargeter.copy().retarget(clip, source, target)
    assert _upper_arm_cosine(source, clip, target, out).min() > 0.99


@pytest.mark.shared
def test_copy_onto_the_a_posed_fbx_spy_keeps_the_performers_arms():
    from meshret.io.fbx import fbx_available

    if not fbx_available():
        pytest.skip("FBX needs Blender's bpy: pip install 'meshret[fbx]' or set MESHRET_BPY_PYTHON")
    from meshret.io.rest_align import align_to_character
    from meshret.retarget import Retargeter

    with pytest.warns(UserWarning, match="read x10"):
        spy = meshret.load_character(shared_path("fbx", "SPY_T_MASTER_RIGED_spys.fbx"))
    assert "LeftArm 32.6°" in arm_rest_line(spy.rig)
    mousey = meshret.load_character(shared_path("mixamo", "characters", "Mousey.npz"))
    clip = align_to_character(meshret.load_motion(shared_path("mixamo", "motions", "Mousey", "Angry.bvh")), mousey)
    clip = clip.slice(0, 60)
    out = Retargeter.copy().retarget(clip, mousey, spy)
    assert _upper_arm_cosine(mousey, clip, spy, out).min() > 0.9  # before: the arms crossed in front
