"""Surface samples: spread by area, or over the arm vertices (the penetration metric's measure)."""

import numpy as np
import pytest
import torch

from meshret.sensors.samples import surface_samples
from meshret.skeleton import ARM_PARTS, JOINT_INDEX

from ..conftest import shared_path


def _hand_share(character, points) -> float:
    """Share of ``points`` (P, 3) whose nearest vertex is a hand-dominated arm vertex."""
    d = torch.cdist(points.double(), character.vertices.double())
    nearest = d.argmin(1)
    dom = character.weights.argmax(1)
    hand = torch.isin(dom, torch.tensor([JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]]))
    return float(hand[nearest].double().mean())


def test_vertex_samples_sit_on_arm_vertices_and_follow_their_count():
    """On the glTF Soldier the hands hold 66 % of the arm vertices on a fifth of the arms' area: samples
    drawn over the vertices land on arm vertices exactly, with those vertices' skin weights, and about as
    many of them on the hands as the vertices; samples drawn by area put far fewer there."""
    from meshret import load_character

    soldier = load_character(shared_path("gltf", "Soldier.glb"))  # glTF: no Blender needed
    arm = torch.isin(soldier.parts, torch.tensor(ARM_PARTS))
    vtx = surface_samples(soldier, 512, 64, 0, "vertex")
    area = surface_samples(soldier, 512, 64, 0, "area")
    p = vtx.rows[:512, 0]
    d = torch.cdist(p.double(), soldier.vertices.double())
    nearest = d.argmin(1)
    assert float(d.min(1).values.max()) < 1e-4 and bool(arm[nearest].all())
    assert torch.allclose(vtx.weights[:512], soldier.weights[nearest], atol=1e-6)
    normals = vtx.rows[:512, 1]
    assert torch.allclose(normals.norm(dim=1), torch.ones(512), atol=1e-4)
    hand_vertices = float((torch.isin(soldier.weights.argmax(1), torch.tensor([JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]]))
                           & arm).sum() / arm.sum())
    assert _hand_share(soldier, p) == pytest.approx(hand_vertices, abs=0.06)
    assert _hand_share(soldier, area.rows[:512, 0]) < hand_vertices - 0.2
    # the body samples do not depend on how the arms are sampled; the same seed gives the same samples
    assert torch.equal(vtx.rows[512:], area.rows[512:])
    assert torch.equal(surface_samples(soldier, 512, 64, 0, "vertex").rows, vtx.rows)


def test_unknown_arm_sampling_is_refused():
    from meshret import samples

    with pytest.raises(ValueError, match="expected one of"):
        surface_samples(samples.character("skinny"), 8, 8, 0, "volume")


def test_the_output_stage_reads_vertex_samples_when_asked():
    """``meshret.Retargeter.retarget(place_arms={"arm_sampling": "vertex"})`` places the arms from samples
    on the arm vertices: it runs, and its push-out moves the arms differently from the area samples'."""
    from meshret import Retargeter, samples

    src, tgt = samples.character("skinny"), samples.character("obese")
    clip = samples.motion(src, "clap").slice(0, 24)
    copy = Retargeter.copy()
    outs = {k: copy.retarget(clip, src, tgt, place_arms={"arm_sampling": k, "arm_samples": 64}, progress=False)
            for k in ("area", "vertex")}
    assert outs["vertex"].num_frames == clip.num_frames
    assert float((outs["vertex"].rotations - outs["area"].rotations).abs().max()) > 1e-4
