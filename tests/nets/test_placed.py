"""The light network with the arm placement as its output stage (meshret.nets.placed)."""

from __future__ import annotations

import torch

from meshret.config import load_recipe, to_plain
from meshret.motion import Motion

TINY = ["model.d_model=16", "model.layers=1", "model.heads=2", "model.ff=16", "model.widths=[8,8,8]"]


def _contact_clip(library):
    clip = next(c for c in library.clips if c.motion == "hand_on_chest_00")
    source = library.characters[clip.character]
    target = next(c for n, c in library.characters.items() if n != clip.character)
    return Motion(clip.root, clip.rotations, clip.fps).resample(30.0), source, target


def _placed_task(seed=0, head_std=0.0):
    from meshret.task import MeshRetTask

    torch.manual_seed(seed)
    task = MeshRetTask(to_plain(load_recipe("pretrained_placed", TINY)))
    if head_std:
        torch.nn.init.normal_(task.net.head.weight, std=head_std)
    return task


def test_an_untrained_placed_network_is_copy_then_the_contact_placement(tiny_library):
    """Zero-initialised residual: the network is Copy, so the whole model must be Copy through the
    placement's contact transfer (the same stage the Copy route runs with ``place_arms``)."""
    from meshret.retarget import Retargeter

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library)
    task = _placed_task()
    assert task.net.placement.push is False
    placed = Retargeter(task).retarget(motion, source, target)
    copy_placed = Retargeter.copy().retarget(motion, source, target, place_arms=task.net.placement_options())
    copy = Retargeter.copy().retarget(motion, source, target)
    assert (placed.rotations - copy.rotations).abs().max() > 1e-2  # the stage moved the arms
    torch.testing.assert_close(placed.rotations, copy_placed.rotations, atol=1e-4, rtol=1e-4)


def test_the_training_forward_runs_the_stage_and_inference_runs_it_once_over_the_clip(tiny_library):
    """``task.retarget`` (training) places each window; ``place=False`` leaves the stage out, and the
    placed output is the stage applied to that unplaced one."""
    from meshret.bank import CharacterBank
    from meshret.nets.arm_placement import place_arms
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.sensors import pose_sensors
    from meshret.skeleton import CANONICAL_PARENTS

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library)
    task = _placed_task(seed=1, head_std=0.05)
    bank = CharacterBank.from_characters([source, target], task.layout)
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    q, root = motion.rotations[None, :20], motion.root[None, :20]
    with torch.no_grad():
        raw = task.retarget(q, root, src, tgt, place=False)[0]
        placed = task.retarget(q, root, src, tgt)[0]
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q), root,
                                 src["offsets"], CANONICAL_PARENTS)
        expected = place_arms(raw["q"], raw["root"], src, tgt, posed_src, task.net.sensor_layout, None,
                              task.net.placement)
    assert (raw["q"] - q).abs().max() > 1e-3  # the randomised residual is not Copy
    assert (placed["q"] - raw["q"]).abs().max() > 1e-3
    torch.testing.assert_close(placed["q"], expected)


def test_a_light_network_runs_its_output_placement_unless_told_not_to(tiny_library):
    """``model.output_placement``: Retargeter's default runs it over the clip after the network (the same
    as asking for those options), ``place_arms=False`` gives the bare network; a wrong key fails the build."""
    import pytest

    from meshret.errors import ConfigError
    from meshret.retarget import Retargeter
    from meshret.task import MeshRetTask

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library)
    node = {"push": False, "contact_margin": 0.8, "mirror": True}
    torch.manual_seed(0)
    recipe = to_plain(load_recipe("pretrained", TINY + [f"model.output_placement={node}"]))
    task = MeshRetTask(recipe)
    shipped = to_plain(load_recipe("pretrained"))["model"]["output_placement"]
    assert task.net.placement_options() == {**shipped, **node}  # the override updates the recipe's node
    node = task.net.placement_options()
    r = Retargeter(task)
    default, bare, asked = (r.retarget(motion, source, target, place_arms=p) for p in (None, False, node))
    torch.testing.assert_close(default.rotations, asked.rotations)
    assert (default.rotations - bare.rotations).abs().max() > 1e-2
    with pytest.raises(ConfigError, match="output_placement"):
        MeshRetTask(to_plain(load_recipe("pretrained", TINY + ["model.output_placement={pushh: true}"])))
