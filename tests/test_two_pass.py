"""Two passes of the light network (:mod:`meshret.nets.two_pass`): the second reads the first's output.

Small random-weight networks on a small procedural pair: with its head at zero the two-pass network is
its first pass exactly (that pass run alone, as a one-pass network with the same weights); with a
trained-looking head its output depends on the first pass's weights (it reads that pass's output, not
Copy), its batched clip path equals the window-by-window one, and the first pass takes no gradient.
"""

from __future__ import annotations

import pytest
import torch

from meshret.config import load_recipe, to_plain
from meshret.inference import RetargetNetwork, forward_pass
from meshret.retarget import Retargeter
from tests.test_retarget_batched import clip, pair_bank  # noqa: F401  (the fixture)

@pytest.fixture(scope="module")
def pair_characters():
    from meshret.procedural.bodies import make_character

    return (make_character("average", seed=0, name="a", resolution=40),
            make_character("cartoon", seed=1, name="b", resolution=40))


SMALL = ["model.d_model=16", "model.layers=1", "model.heads=2", "model.ff=16", "model.widths=[8,8,16]",
         "model.feature_stride=1"]


def small_networks(seed: int = 0):
    """(two-pass network, one-pass network with the two-pass network's first-pass weights)."""
    torch.manual_seed(seed)
    two = RetargetNetwork(to_plain(load_recipe("pretrained_two_pass", SMALL)))
    torch.nn.init.normal_(two.net.first.head.weight, std=0.05)  # zero-initialised: the first pass would be Copy
    one = RetargetNetwork(to_plain(load_recipe("pretrained", SMALL)))
    one.net.load_state_dict(two.net.first.state_dict())
    return two.eval(), one.eval()


def test_untrained_second_pass_is_the_first_pass(pair_bank):  # noqa: F811
    two, one = small_networks(1)
    q, root = clip(41, seed=2)
    with torch.no_grad():
        b = Retargeter(one, window=8, overlap=3)._network(q, root, pair_bank)
        assert (b - q).abs().max() > 1e-2  # the first pass is not Copy
        r = Retargeter(two, window=8, overlap=3)
        q_first = r._network(q, root, pair_bank, net=two.net.first_pass())
        torch.testing.assert_close(q_first, b, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(r._network(q, root, pair_bank, q_base=q_first), b, atol=1e-5, rtol=1e-5)


def test_second_pass_corrects_the_first_pass_output_on_both_paths(pair_bank):  # noqa: F811
    """The whole-clip retarget runs pass 1 then pass 2 on its output; batched equals window by window, and
    the output moves when only the first pass's weights change (pass 2 reads its output, not Copy)."""
    two, _ = small_networks(3)
    torch.nn.init.normal_(two.net.head.weight, std=0.05)
    q, root = clip(41, seed=4)
    src, tgt = pair_bank.select(torch.tensor([0])), pair_bank.select(torch.tensor([1]))
    r = Retargeter(two, window=8, overlap=3)
    with torch.no_grad():
        q_first = r._network(q, root, pair_bank, net=two.net.first_pass())
        batched = r._network(q, root, pair_bank, q_base=q_first, batched=True)
        windowed = r._network(q, root, pair_bank, q_base=q_first, batched=False)
        torch.testing.assert_close(batched, windowed, atol=1e-5, rtol=1e-5)
        assert (batched - q_first).abs().max() > 1e-2  # the second pass corrects
        q_first_windowed = r._network(q, root, pair_bank, net=two.net.first_pass(), batched=False)
        torch.testing.assert_close(q_first_windowed, q_first, atol=1e-5, rtol=1e-5)
        # one window by hand: forward_pass of the second pass on the first pass's window output
        s = r._windows(41)[1]
        w = forward_pass(two.field, two.net, two.coords, two.parts, q[None, s:s + 8], root[None, s:s + 8], src, tgt,
                         False, q_base=forward_pass(two.field, two.net.first, two.coords, two.parts, q[None, s:s + 8],
                                                    root[None, s:s + 8], src, tgt, False)[0]["q"])[0]["q"][0]
        assert w.shape == (8, 22, 6)
        before = batched.clone()
        torch.nn.init.normal_(two.net.first.head.weight, std=0.05)
        q_first2 = r._network(q, root, pair_bank, net=two.net.first_pass())
        assert (r._network(q, root, pair_bank, q_base=q_first2) - before).abs().max() > 1e-2


def test_retarget_runs_the_two_passes_then_the_stage(pair_characters):
    """``Retargeter.retarget`` with a two-pass network: pass 1 over the clip, pass 2 on its output (no stage:
    exactly that); with the recipe's output stage the hips and legs still keep Copy's rotations."""
    from meshret.bank import CharacterBank
    from meshret.motion import Motion
    from meshret.skeleton import CANONICAL_JOINTS, JOINT_INDEX

    a, b = pair_characters
    two, _ = small_networks(9)
    torch.nn.init.normal_(two.net.head.weight, std=0.05)
    q, root = clip(40, seed=10)
    m = Motion(root, q, 30.0, list(CANONICAL_JOINTS), name="clip")
    r = Retargeter(two, window=8, overlap=3)
    bank = CharacterBank.from_characters([a, b], "paper")
    with torch.no_grad():
        q_first = r._network(q, root, bank, net=two.net.first_pass())
        want = r._network(q, root, bank, q_base=q_first)
    got = r.retarget(m, a, b, place_arms=False, progress=False)
    torch.testing.assert_close(got.rotations, want, atol=1e-5, rtol=1e-5)
    staged = r.retarget(m, a, b, progress=False)  # the recipe's output stage after the two passes
    legs = [JOINT_INDEX[j] for j in ("Hips", "Spine", "LeftUpLeg", "RightLeg")]
    torch.testing.assert_close(staged.rotations[:, legs], q[:, legs], atol=1e-4, rtol=1e-4)
    assert (staged.rotations - got.rotations).abs().max() > 1e-3  # the stage ran


def test_first_pass_takes_no_gradient_and_stays_in_eval_mode(pair_bank):  # noqa: F811
    two, _ = small_networks(5)
    torch.nn.init.normal_(two.net.head.weight, std=0.05)
    two.train()
    assert not two.net.first.training and two.net.training
    q, root = clip(12, seed=6)
    src, tgt = pair_bank.select(torch.tensor([0])), pair_bank.select(torch.tensor([1]))
    with torch.no_grad():
        q_first = forward_pass(two.field, two.net.first, two.coords, two.parts, q[None], root[None], src, tgt,
                               False)[0]["q"]
    out = forward_pass(two.field, two.net, two.coords, two.parts, q[None], root[None], src, tgt, False,
                       q_base=q_first)[0]["q"]
    out.square().sum().backward()
    assert all(p.grad is None for p in two.net.first.parameters())
    assert two.net.head.weight.grad is not None and two.net.head.weight.grad.abs().sum() > 0


def test_initial_weights_go_to_both_passes_with_a_fresh_second_head():
    """``init_weights: pretrained`` on the recipe: both passes hold the bundled network's weights, the
    second pass's head at zero (untrained, the two passes are the bundled network)."""
    from meshret.retarget import PRETRAINED_WEIGHTS, load_checkpoint
    from meshret.task import MeshRetTask
    from meshret.training import load_initial_weights

    task = MeshRetTask(to_plain(load_recipe("pretrained_two_pass")))
    load_initial_weights(task, "pretrained")
    bundled = {k[4:]: v for k, v in load_checkpoint(PRETRAINED_WEIGHTS)["state_dict"].items() if k.startswith("net.")}
    first = task.net.first.state_dict()
    second = task.net.state_dict()
    assert bundled.keys() == first.keys()
    assert all(torch.equal(first[k], v) for k, v in bundled.items())
    assert all(torch.equal(second[k], v) for k, v in bundled.items() if not k.startswith("head."))
    assert bundled["head.weight"].abs().sum() > 0 and second["head.weight"].abs().sum() == 0
    assert all(not p.requires_grad for p in task.net.first.parameters())
    # a run started from an earlier two-pass run keeps its second pass's head
    torch.nn.init.normal_(task.net.head.weight, std=0.05)
    again = MeshRetTask(to_plain(load_recipe("pretrained_two_pass")))
    again.load_state_dict(task.net.initial_state(task.state_dict()))
    assert torch.equal(again.net.head.weight, task.net.head.weight)


def test_a_first_pass_is_read_only_by_a_frame_local_network(pair_bank):  # noqa: F811
    """A first pass that is not the light network (the paper's, without per-frame latents) is refused with
    the key's reason, not run through another network's task."""
    from meshret.errors import ConfigError
    from tests.test_retarget_batched import tiny_retargeter

    r, other = tiny_retargeter("meshret"), tiny_retargeter("meshret", seed=1)
    q, root = clip(20, seed=8)
    with pytest.raises(ConfigError, match="first pass"):
        r._network(q, root, pair_bank, net=other.task.net)
