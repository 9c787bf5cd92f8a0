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


def test_the_push_out_inside_a_batch_of_many_targets_is_each_target_alone(tiny_library):
    """``push: true`` in training: each batch item reads its own target's surface samples (the body
    samples' tangent planes, no distance grid). Two targets stacked must give what each gives alone, and
    the push-out must change the contact-only result."""
    from dataclasses import replace

    from meshret.bank import CharacterBank
    from meshret.nets.arm_placement import PlacementOptions, place_arms
    from meshret.registry import SENSOR_LAYOUTS
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.sensors import pose_sensors
    from meshret.sensors.samples import stack_samples
    from meshret.skeleton import CANONICAL_PARENTS

    torch.set_num_threads(1)
    motion, source, _ = _contact_clip(tiny_library)
    targets = [c for n, c in tiny_library.characters.items() if n != source.name][:2]
    layout = SENSOR_LAYOUTS.build("paper")
    bank = CharacterBank.from_characters([source, source, *targets], layout)
    src, tgt = bank.select(torch.tensor([0, 1])), bank.select(torch.tensor([2, 3]))
    smp = stack_samples(targets, n_arm=64, n_body=192, seed=0)
    q = motion.rotations[None, :12].expand(2, -1, -1, -1)
    root = motion.root[None, :12].expand(2, -1, -1)
    posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(q), root,
                             src["offsets"], CANONICAL_PARENTS)
    opts = PlacementOptions(push=True, passes=2, stride=3, mirror=True, contact_margin=0.8)
    both = place_arms(q, root, src, tgt, posed_src, layout, (smp.rows, smp.weights, smp.n_arm), opts)
    for i in range(2):
        one = lambda d: {k: v[i:i + 1] for k, v in d.items()}  # noqa: E731
        alone = place_arms(q[i:i + 1], root[i:i + 1], one(src), one(tgt), posed_src[i:i + 1], layout,
                           (smp.rows[i:i + 1], smp.weights[i:i + 1], smp.n_arm), opts)
        torch.testing.assert_close(both[i:i + 1], alone)
    contact_only = place_arms(q, root, src, tgt, posed_src, layout, None, replace(opts, push=False))
    assert (both - contact_only).abs().max() > 1e-3


def test_the_staged_recipe_trains_through_the_push_out(tiny_library):
    """``pretrained_staged``: the task hands the network its targets' samples, the loss reads the placed
    pose, and the gradient reaches the residual head (zero at the start: Copy through the stage)."""
    from meshret.bank import CharacterBank
    from meshret.task import MeshRetTask

    torch.set_num_threads(1)
    torch.manual_seed(0)
    task = MeshRetTask(to_plain(load_recipe("pretrained_staged", TINY)))
    assert task.net.reads_samples and task.needs_samples
    chars = list(tiny_library.characters.values())[:3]
    task.bank = CharacterBank.from_characters(chars, task.layout)
    task.attach_characters(chars)
    motion, _, _ = _contact_clip(tiny_library)
    batch = {"q_src": motion.rotations[None, :10].expand(2, -1, -1, -1).clone(),
             "root_src": motion.root[None, :10].expand(2, -1, -1).clone(),
             "src": torch.tensor([0, 0]), "tgt": torch.tensor([1, 2]), "has_gt": torch.zeros(2)}
    batch["q_gt"], batch["root_gt"] = batch["q_src"].clone(), batch["root_src"].clone()
    ctx = task.loss_context(batch)
    total, _ = task.losses(ctx)
    total.backward()
    assert task.net.head.weight.grad.abs().sum() > 0
    # the push-out did run on the samples the task handed over: without it the placed pose differs
    from dataclasses import replace

    task.net.placement = replace(task.net.placement, push=False)
    with torch.no_grad():
        contact_only = task.loss_context(batch)["q_pred"]
    assert (ctx["q_pred"].detach() - contact_only).abs().max() > 1e-3
