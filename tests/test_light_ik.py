"""The light network with a displacement head solved by two-bone IK (:mod:`meshret.nets.light_ik`).

Small random-weight networks on a small procedural pair: with the displacement head at zero it is the
light network with the same weights (to the solve's reach clamp); a displacement moves each wrist by
exactly that many cm in the hips' frame where it is within reach, bone lengths kept; the gradient
reaches the zero-initialised head; the batched clip path equals the window-by-window one; the bundled
weights load into it with the head at zero.
"""

from __future__ import annotations

import pytest
import torch

from meshret.config import load_recipe, to_plain
from meshret.inference import RetargetNetwork, forward_pass
from meshret.kinematics import forward_kinematics
from meshret.nets.light_ik import arm_joint_positions
from meshret.retarget import Retargeter
from meshret.rotations import rotation_6d_to_matrix
from meshret.skeleton import CANONICAL_PARENTS
from tests.test_retarget_batched import clip, pair_bank  # noqa: F401  (the fixture)
from tests.test_two_pass import SMALL


def small_networks(seed: int = 0):
    """(IK network, light network with the same weights; the rotation head random so neither is Copy)."""
    torch.manual_seed(seed)
    ik = RetargetNetwork(to_plain(load_recipe("pretrained_ik", SMALL + ["init_weights=null"])))
    torch.nn.init.normal_(ik.net.head.weight, std=0.05)
    one = RetargetNetwork(to_plain(load_recipe("pretrained", SMALL)))
    one.net.load_state_dict({k: v for k, v in ik.net.state_dict().items() if not k.startswith("ik_head.")})
    return ik.eval(), one.eval()


def _window(net, bank, q, root):
    src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
    return forward_pass(net.field, net.net, net.coords, net.parts, q[None], root[None], src, tgt, False)[0], tgt


def test_zero_head_is_the_light_network(pair_bank):  # noqa: F811
    ik, one = small_networks(1)
    q, root = clip(41, seed=2)
    with torch.no_grad():  # one window (the clip path cross-fades 6D, which the solve returns normalised)
        a = rotation_6d_to_matrix(_window(ik, pair_bank, q, root)[0]["q"])
        b = rotation_6d_to_matrix(_window(one, pair_bank, q, root)[0]["q"])
    assert (b - rotation_6d_to_matrix(q[None])).abs().max() > 1e-2  # the residual head is not Copy
    torch.testing.assert_close(a, b, atol=2e-4, rtol=0)


def test_displacement_moves_the_wrists_by_that_much_in_the_hips_frame(pair_bank):  # noqa: F811
    ik, one = small_networks(2)
    q, root = clip(12, seed=3)
    with torch.no_grad():
        ref, tgt = _window(one, pair_bank, q, root)
        g = forward_kinematics(rotation_6d_to_matrix(ref["q"]), ref["root"], tgt["offsets"][:, None], CANONICAL_PARENTS)
        arm = arm_joint_positions(g[1], "Hand")[:, :, 0] - arm_joint_positions(g[1], "Arm")[:, :, 0]
        sign = -float(torch.sign((arm * g[0][:, :, 0, :, 0]).sum(-1).mean()))  # towards the shoulder: in reach
        # left wrist 3 % of the hip height along the hips' x, right elbow leaning; nothing else
        ik.net.ik_head.bias.zero_()
        ik.net.ik_head.bias[0] = 0.03 * sign
        ik.net.ik_head.bias[9:12] = torch.tensor([0.0, 0.0, 0.05])
        out, _ = _window(ik, pair_bank, q, root)
    offs = tgt["offsets"][:, None]
    g_ref = forward_kinematics(rotation_6d_to_matrix(ref["q"]), ref["root"], offs, CANONICAL_PARENTS)
    g_out = forward_kinematics(rotation_6d_to_matrix(out["q"]), out["root"], offs, CANONICAL_PARENTS)
    want = g_ref[0][:, :, 0, :, 0] * 0.03 * sign * tgt["hip_height"]  # along the hips' x axis, cm
    moved = arm_joint_positions(g_out[1], "Hand") - arm_joint_positions(g_ref[1], "Hand")
    # where the goal is within reach (1 cm short of the straight arm) the wrist gets there exactly
    S = arm_joint_positions(g_ref[1], "Arm")[:, :, 0]
    reach = (arm_joint_positions(g_ref[1], "ForeArm")[:, :, 0] - S).norm(dim=-1) + \
        (arm_joint_positions(g_ref[1], "Hand")[:, :, 0] - arm_joint_positions(g_ref[1], "ForeArm")[:, :, 0]).norm(dim=-1)
    ok = (arm_joint_positions(g_ref[1], "Hand")[:, :, 0] + want - S).norm(dim=-1) < reach - 1.0
    assert ok.sum() >= 3
    torch.testing.assert_close(moved[:, :, 0][ok], want[ok], atol=1e-3, rtol=1e-3)
    torch.testing.assert_close(moved[:, :, 1], torch.zeros_like(moved[:, :, 1]), atol=1e-3, rtol=0)
    for joint in ("Arm", "ForeArm"):  # the arm keeps its bones
        for g in (g_ref, g_out):
            assert arm_joint_positions(g[1], joint).shape == (1, 12, 2, 3)
    up = lambda g: (arm_joint_positions(g[1], "ForeArm") - arm_joint_positions(g[1], "Arm")).norm(dim=-1)  # noqa: E731
    fore = lambda g: (arm_joint_positions(g[1], "Hand") - arm_joint_positions(g[1], "ForeArm")).norm(dim=-1)  # noqa: E731
    torch.testing.assert_close(up(g_out), up(g_ref), atol=1e-3, rtol=0)
    torch.testing.assert_close(fore(g_out), fore(g_ref), atol=1e-3, rtol=0)
    # the right elbow moved (its hint leans), its wrist did not; torso untouched
    assert (arm_joint_positions(g_out[1], "ForeArm")[:, :, 1] - arm_joint_positions(g_ref[1], "ForeArm")[:, :, 1]).norm(dim=-1).max() > 0.1
    torch.testing.assert_close(g_out[1][:, :, :5], g_ref[1][:, :, :5])


def test_gradient_reaches_the_zero_head(pair_bank):  # noqa: F811
    ik, _ = small_networks(3)
    ik.train()
    q, root = clip(10, seed=5)
    out, tgt = _window(ik, pair_bank, q, root)
    g = forward_kinematics(rotation_6d_to_matrix(out["q"]), out["root"], tgt["offsets"][:, None], CANONICAL_PARENTS)
    arm_joint_positions(g[1], "Hand").sum().backward()
    assert ik.net.ik_head.weight.grad is not None and ik.net.ik_head.bias.grad.abs().max() > 1e-3


def test_batched_clip_path_equals_windows(pair_bank):  # noqa: F811
    ik, _ = small_networks(4)
    torch.nn.init.normal_(ik.net.ik_head.weight, std=0.01)
    q, root = clip(41, seed=6)
    r = Retargeter(ik, window=8, overlap=3)
    with torch.no_grad():
        a = r._network(q, root, pair_bank, batched=True)
        b = r._network(q, root, pair_bank, batched=False)
        c = Retargeter(small_networks(4)[0], window=8, overlap=3)._network(q, root, pair_bank)
    torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)
    assert (a - c).abs().max() > 1e-3  # the head moved the arms


def test_bundled_weights_start_it_at_the_bundled_network():
    from meshret.training import load_initial_weights
    from meshret.task import MeshRetTask

    task = MeshRetTask(to_plain(load_recipe("pretrained_ik")))
    load_initial_weights(task, "pretrained")
    assert task.net.ik_head.weight.abs().max() == 0 and task.net.head.weight.abs().max() > 0


def test_head_without_offsets_is_a_clear_error():
    ik, _ = small_networks(0)
    h = torch.zeros(1, 4, ik.net.head.in_features)
    q = torch.zeros(1, 4, 22, 6)
    with pytest.raises(ValueError, match="offsets_tgt"):
        ik.net.temporal_head(h, q, torch.zeros(1, 4, 3), torch.ones(1), torch.ones(1))
