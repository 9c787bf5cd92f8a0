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
    """The placed network's test clip (a hand on the chest) cut to its first ``frames``."""
    from tests.nets.test_placed import _contact_clip as whole_clip

    m, source, target = whole_clip(library)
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


def _guard_inputs(library, frames=30):
    from meshret.bank import CharacterBank
    from meshret.body_sdf import body_sdf
    from meshret.nets.arm_placement import every_nth_frame
    from meshret.registry import SENSOR_LAYOUTS
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.sensors import pose_sensors
    from meshret.sensors.samples import stack_samples
    from meshret.skeleton import CANONICAL_PARENTS

    motion, source, target = _contact_clip(library, frames)
    layout = SENSOR_LAYOUTS.build("paper")
    bank = CharacterBank.from_characters([source, target], layout)
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    idx = every_nth_frame(frames, 3)
    posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(motion.rotations[idx][None]),
                             motion.root[idx][None], src["offsets"], CANONICAL_PARENTS)
    smp = stack_samples([target], n_arm=64, n_body=256, seed=0)
    return motion, src, tgt, posed_src, layout, (smp.rows, smp.weights, smp.n_arm), body_sdf(target)


def _shares(out, q, base):
    """Per frame and arm joint, s with out - q = s (base - q) (None where base = q)."""
    d, e = (out - q)[0], (base - q)[0]
    return (d * e).sum(-1) / (e * e).sum(-1).clamp(min=1e-12), d


def test_guard_near_contacts_undoes_the_residual_as_the_source_hands_touch(tiny_library):
    from meshret.nets.after_stage import BaseGuardOptions, guard_to_base
    from meshret.skeleton import JOINT_INDEX

    torch.set_num_threads(1)
    motion, src, tgt, posed_src, layout, samples, sdf = _guard_inputs(tiny_library)
    base = motion.rotations[None]
    q = base.clone()
    arms = [JOINT_INDEX[j] for j in ARMS]
    q[:, :, arms, :3] += 0.1  # a residual on the arms only
    root = motion.root[None]
    off = guard_to_base(q, base, root, src, tgt, posed_src, layout, BaseGuardOptions(near_contacts=0.0, sink_guard=None))
    assert torch.equal(off, q)
    out = guard_to_base(q, base, root, src, tgt, posed_src, layout, BaseGuardOptions(near_contacts=1.0, sink_guard=None))
    s, d = _shares(out, q, base)
    others = [j for j in range(22) if j not in arms]
    assert torch.equal(out[0][:, others], q[0][:, others])
    torch.testing.assert_close(d[:, arms], s[:, arms, None] * (base - q)[0][:, arms])  # on the way to the base
    assert s[:, arms].min() >= -1e-6 and s[:, arms].max() <= 1 + 1e-6
    assert s[:, arms].max() > 0.5  # the hand-on-chest clip touches: the residual is largely undone there
    unchanged = guard_to_base(base, base, root, src, tgt, posed_src, layout, BaseGuardOptions())
    assert torch.equal(unchanged, base)  # a residual of zero stays zero, bit for bit


def test_sink_guard_puts_an_arm_driven_into_the_body_back_to_the_placed_one():
    """The placed pose the T-pose (arms out), the network's output the left upper arm swung into the
    torso: the guard puts the left arm back to the placed one and leaves the right arm as it came."""
    from meshret.bank import CharacterBank
    from meshret.body_sdf import body_sdf
    from meshret.nets.after_stage import BaseGuardOptions, guard_to_base
    from meshret.procedural.bodies import make_character
    from meshret.registry import SENSOR_LAYOUTS
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.sensors import pose_sensors
    from meshret.sensors.samples import stack_samples
    from meshret.skeleton import CANONICAL_PARENTS, JOINT_INDEX
    from tests.nets.test_arm_placement import _sunk_left_arm

    torch.set_num_threads(1)
    target = make_character("obese", seed=1)
    layout = SENSOR_LAYOUTS.build("paper")
    bank = CharacterBank.from_characters([target, target], layout)
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    q_sunk, q_out, root = _sunk_left_arm(target, frames=10)
    q_sunk = q_sunk.clone()
    right = [JOINT_INDEX[j] for j in ARMS[4:]]
    q_sunk[:, :, right, :3] += 0.05  # a small residual on the right arm, outside the body
    posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q_out[:, ::3]),
                             root[:, ::3], src["offsets"], CANONICAL_PARENTS)
    smp = stack_samples([target], n_arm=128, n_body=64, seed=0)
    out = guard_to_base(q_sunk, q_out, root, src, tgt, posed_src, layout,
                        BaseGuardOptions(near_contacts=0.0, sink_guard=0.1, sigma=0.0),
                        (smp.rows, smp.weights, smp.n_arm), body_sdf(target))
    left = [JOINT_INDEX[j] for j in ARMS[:4]]
    torch.testing.assert_close(out[:, :, left], q_out[:, :, left])  # back to the placed arm
    torch.testing.assert_close(out[:, :, right], q_sunk[:, :, right])  # untouched: it sinks no deeper
    unguarded = guard_to_base(q_sunk, q_out, root, src, tgt, posed_src, layout,
                              BaseGuardOptions(near_contacts=0.0, sink_guard=None), None, None)
    assert torch.equal(unguarded, q_sunk)


def test_untrained_with_its_guard_it_is_still_copy_through_the_placement(tiny_library):
    from meshret.retarget import Retargeter

    torch.set_num_threads(1)
    motion, source, target = _contact_clip(tiny_library)
    from meshret.task import MeshRetTask

    task = MeshRetTask(to_plain(load_recipe("pretrained_after_stage",
                                            TINY + ["+model.output_guard={near_contacts: 1.0, sink_guard: 2.0}"])))
    assert task.net.output_guard_options()["sink_guard"] == 2.0
    out = Retargeter(task).retarget(motion, source, target)
    placed = Retargeter.copy().retarget(motion, source, target, place_arms=task.net.input_placement_options())
    torch.testing.assert_close(out.rotations, placed.rotations, atol=1e-5, rtol=1e-5)
    with pytest.raises(ConfigError, match="model.output_guard"):
        MeshRetTask(to_plain(load_recipe("pretrained_after_stage", TINY + ["+model.output_guard={nope: 1}"])))
