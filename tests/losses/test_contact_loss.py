"""The contact-keeping loss against hand-computed gaps, and its skip_paired option."""

import torch

from meshret.registry import LOSSES


def _ctx(src_gap, tgt_gaps, paired):
    """Two sensors (a hand's and the body's) ``src_gap`` apart in the source, ``tgt_gaps[b]`` in item b (cm,
    arm radius 2 cm on both characters)."""
    B = len(tgt_gaps)

    def posed(gaps):
        p = torch.zeros(B, 1, 2, 4, 3)
        p[:, :, 1, :, 0] = torch.tensor(gaps, dtype=torch.float32).reshape(B, 1, 1)
        return p

    side = {"arm_radius": torch.full((B,), 2.0), "sensor_valid": torch.ones(B, 2, dtype=torch.bool)}
    batch = {"has_gt": torch.tensor(paired), "src": torch.zeros(B, dtype=torch.long),
             "tgt": torch.ones(B, dtype=torch.long)}
    return {"posed_src": posed([src_gap] * B), "posed_pred": posed(tgt_gaps), "src": side, "tgt": side,
            "contact_groups": (torch.tensor([0]), torch.tensor([1])), "batch": batch}


def test_contact_loss_is_the_huber_of_the_gap_in_arm_radii():
    loss = LOSSES.build({"type": "contact"})
    # source 2 cm = 1 radius (a contact); target 3 cm = 1.5 radii: gap 0.5, squared 0.25
    assert torch.isclose(loss(_ctx(2.0, [3.0], [False])), torch.tensor(0.25))
    # gap 2 radii: linear beyond one radius, 2 * 2 - 1 = 3
    assert torch.isclose(loss(_ctx(2.0, [6.0], [False])), torch.tensor(3.0))
    assert loss(_ctx(2.0, [1.0], [False])) == 0  # closer than the source: not a loss
    assert loss(_ctx(5.0, [20.0], [False])) == 0  # 2.5 radii apart in the source: not a contact


def test_skip_paired_leaves_out_items_with_a_target_motion():
    plain = LOSSES.build({"type": "contact"})
    skip = LOSSES.build({"type": "contact", "skip_paired": True})
    ctx = _ctx(2.0, [3.0, 6.0], [False, True])
    assert torch.isclose(plain(ctx), torch.tensor((0.25 + 3.0) / 2))
    assert torch.isclose(skip(ctx), torch.tensor(0.25))  # only the unpaired item counts
    same = _ctx(2.0, [3.0, 6.0], [False, True])
    same["batch"]["tgt"] = torch.zeros(2, dtype=torch.long)  # on the performer itself the "truth" is Copy
    assert torch.isclose(skip(same), plain(same))
    assert skip(_ctx(2.0, [6.0], [True])) == 0


def test_min_distance_floors_the_distance_a_contact_asks_for():
    """A source hand sunk onto its body (0.2 cm = 0.1 radii) asks the target's for 0.1 radii, unless the
    floor (0.5 radii = 1 cm) says the hand may stay that far off; beyond the floor the gap counts from it."""
    plain = LOSSES.build({"type": "contact"})
    floored = LOSSES.build({"type": "contact", "min_distance": 0.5})
    assert torch.isclose(plain(_ctx(0.2, [0.8], [False])), torch.tensor(0.3 ** 2))  # 0.4 - 0.1 radii
    assert floored(_ctx(0.2, [0.8], [False])) == 0  # 0.4 radii: inside the floor
    assert torch.isclose(floored(_ctx(0.2, [1.6], [False])), torch.tensor(0.3 ** 2))  # 0.8 - 0.5 radii
    assert torch.isclose(floored(_ctx(2.0, [3.0], [False])), torch.tensor(0.25))  # above the floor: as plain
