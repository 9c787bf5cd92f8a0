"""The light network after the arm placement (meshret.nets.after_stage): placement on Copy first, then a
residual on the placed pose, the same function in training and at inference."""

from __future__ import annotations

import pytest
import torch

from meshret.config import load_recipe, to_plain
from meshret.errors import ConfigError
from meshret.motion import Motion

TINY = ["model.d_model=16", "model.layers=1", "model.heads=2", "model.ff=16", "model.widths=[8,8,8]",
        "model.feature_stride=1"]
ARMS = ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm", "RightHand")


def _contact_clip(library, frames=45):
    clip = next(c for c in library.clips if c.motion == "hand_on_chest_00")
    source = library.characters[clip.character]
    target = next(c for n, c in library.characters.items() if n != clip.character)
    m = Motion(clip.root, clip.rotations, clip.fps).resample(30.0)
    return Motion(m.root[:frames], m.rotations[:frames], 30.0, list(m.joint_names)), source, target


def _task(head_std=0.0, seed=0):
    from meshret.task import MeshRetTask

    torch.manual_seed(seed)
    task = MeshRetTask(to_plain(load_recipe("pretrained_after_stage", TINY)))
    if head_std:
        torch.nn.init.normal_(task.net.head.weight, std=head_std)
    return task


def test_untrained_it_is_copy_through_its_placement_and_false_leaves_the_placement_out(tiny_library):
    from meshret.retarget import Retargeter

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library)
    task = _task()
    assert task.net.placement_options() is None  # nothing runs after the network
    stage = task.net.input_placement_options()
    out = Retargeter(task).retarget(motion, source, target)
    placed = Retargeter.copy().retarget(motion, source, target, place_arms=stage)
    copy = Retargeter.copy().retarget(motion, source, target)
    assert (placed.rotations - copy.rotations).abs().max() > 1e-2  # the placement moved the arms
    torch.testing.assert_close(out.rotations, placed.rotations, atol=1e-5, rtol=1e-5)
    bare = Retargeter(task).retarget(motion, source, target, place_arms=False)
    torch.testing.assert_close(bare.rotations, copy.rotations, atol=1e-5, rtol=1e-5)


def test_the_residual_lands_on_the_placed_arms_and_both_inference_paths_agree(tiny_library):
    """With a non-zero head: only the eight arm joints leave the placed pose; the clip's latents computed
    once (batched) give what the windows one by one through ``task.retarget(q_base=...)`` give."""
    from meshret.retarget import Retargeter
    from meshret.skeleton import JOINT_INDEX

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library)
    task = _task(head_std=0.05, seed=1)
    placed = Retargeter.copy().retarget(motion, source, target, place_arms=task.net.input_placement_options())
    r = Retargeter(task)
    batched = r.retarget(motion, source, target)
    r.batched = False
    windowed = r.retarget(motion, source, target)
    torch.testing.assert_close(batched.rotations, windowed.rotations, atol=1e-5, rtol=1e-5)
    diff = (batched.rotations - placed.rotations).abs().amax((0, 2))  # (22,)
    arms = torch.tensor([JOINT_INDEX[j] for j in ARMS])
    others = torch.ones(22, dtype=torch.bool)
    others[arms] = False
    assert diff[arms].max() > 1e-3 and diff[others].max() < 1e-6


def test_training_reads_the_items_placed_pose(tiny_library):
    """``loss_context`` with ``q_base`` in the batch: the residual is added to it, the "Copy" inputs are
    read on it, and the losses that keep the output near a pose (rec, smooth) read it as that pose."""
    from meshret.bank import CharacterBank

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library, frames=20)
    task = _task()
    task.bank = CharacterBank.from_characters([source, target], task.layout)
    task.attach_characters([source, target])
    base = motion.rotations.clone()
    base[:, 12:, :3] += 0.05  # any pose other than Copy
    batch = {"src": torch.tensor([0]), "tgt": torch.tensor([1]), "q_src": motion.rotations[None],
             "root_src": motion.root[None], "q_gt": motion.rotations[None], "root_gt": motion.root[None],
             "has_gt": torch.tensor([False]), "q_base": base[None], "has_base": torch.tensor([True])}
    ctx = task.loss_context(batch)
    torch.testing.assert_close(ctx["q_pred"], base[None])  # zero head: exactly the base
    assert torch.equal(ctx["q_src"], base[None])
    without = task.loss_context({k: v for k, v in batch.items() if k not in ("q_base", "has_base")})
    torch.testing.assert_close(without["q_pred"], motion.rotations[None])  # no base: Copy
    total, _ = task.losses(ctx)
    total.backward()
    assert task.net.head.weight.grad is not None and task.net.head.weight.grad.abs().sum() > 0


def test_initial_weights_keep_the_features_and_zero_the_head(tmp_path):
    from meshret.task import MeshRetTask
    from meshret.training import load_initial_weights

    torch.manual_seed(0)
    recipe = to_plain(load_recipe("pretrained_after_stage", TINY))
    earlier = MeshRetTask(recipe)
    torch.nn.init.normal_(earlier.net.head.weight, std=0.1)
    path = tmp_path / "w.pt"
    torch.save({"state_dict": earlier.state_dict(), "meshret": {"recipe": recipe, "format": 1}}, path)
    fresh = MeshRetTask(recipe)
    load_initial_weights(fresh, str(path))
    assert fresh.net.head.weight.abs().max() == 0
    torch.testing.assert_close(fresh.net.mix.weight, earlier.net.mix.weight)


def test_the_recipe_must_name_the_placement_before_and_none_after():
    from meshret.nets.after_stage import AfterStageLightRetargeterNet

    with pytest.raises(ConfigError, match="model.input_placement"):
        AfterStageLightRetargeterNet()
    with pytest.raises(ConfigError, match="model.output_placement"):
        AfterStageLightRetargeterNet(input_placement={"push": False}, output_placement={"push": False})
    with pytest.raises(ConfigError, match="model.input_placement"):
        AfterStageLightRetargeterNet(input_placement={"no_such_option": 1})
