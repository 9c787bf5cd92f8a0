"""Losses: the values the paper's definitions imply on simple cases, masking, the recipe helper."""

from __future__ import annotations

import pytest
import torch

from meshret.errors import ConfigError
from meshret.losses import PAPER_LOSSES, LossSet, discriminator_loss, global_rotations
from meshret.registry import LOSSES
from meshret.rotations import identity_6d, matrix_to_6d
from meshret.skeleton import END_EFFECTORS, JOINT_INDEX
from tests.nets.stand_ins import FieldGroup, random_field


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def rand_q(B=2, T=3):
    return identity_6d(B, T, 22) + 0.3 * torch.randn(B, T, 22, 6)


def negated(field):
    return {g: FieldGroup(torch.cat([-f.values[..., :3], f.values[..., 3:]], -1), f.validity) for g, f in field.items()}


def test_rec():
    loss = LOSSES.build({"type": "rec"})
    q = rand_q()
    assert loss({"q_pred": q, "q_src": q}) == 0
    q2 = q.clone()
    q2[..., 0] += 1.0
    torch.testing.assert_close(loss({"q_pred": q2, "q_src": q}), torch.tensor(1.0))


def test_dmi_identical_and_negated():
    loss = LOSSES.build({"type": "dmi", "weight": 5})
    assert loss.weight == 5
    f = random_field(2, 3)
    torch.testing.assert_close(loss({"field_src": f, "field_pred": f}), torch.tensor(-1.0))
    torch.testing.assert_close(loss({"field_src": f, "field_pred": negated(f)}), torch.tensor(1.0))


def test_dmi_uses_pred_validity_ignores_invalid_and_zero_vectors():
    loss = LOSSES.build("dmi")
    f = random_field(2, 3)
    pred = {}
    for g, fg in f.items():
        v = fg.values.clone()
        bad = torch.rand(fg.validity.shape) < 0.3
        v[bad] = float("nan")  # garbage where the prediction marks pairs invalid
        pred[g] = FieldGroup(v, fg.validity & ~bad)
    torch.testing.assert_close(loss({"field_src": f, "field_pred": pred}), torch.tensor(-1.0))
    # zero-length vectors: finite value and gradient
    leaves = {g: torch.zeros_like(fg.values[..., :3]).requires_grad_() for g, fg in f.items()}
    zeros = {g: FieldGroup(torch.cat([leaves[g], fg.values[..., 3:]], -1), fg.validity) for g, fg in f.items()}
    val = loss({"field_src": f, "field_pred": zeros})
    assert torch.isfinite(val) and -1 <= val <= 1
    val.backward()
    assert all(torch.isfinite(x.grad).all() for x in leaves.values())
    # no valid pair at all -> 0
    none = {g: FieldGroup(fg.values, torch.zeros_like(fg.validity)) for g, fg in f.items()}
    assert loss({"field_src": f, "field_pred": none}) == 0


def test_dmi_lies_in_range():
    loss = LOSSES.build("dmi")
    a, b = random_field(2, 3), random_field(2, 3)
    assert -1 <= loss({"field_src": a, "field_pred": b}) <= 1


def test_ef():
    loss = LOSSES.build("ef")
    q = rand_q()
    assert loss({"q_src": q, "q_pred": q}) == 0
    q2 = q.clone()
    q2[..., JOINT_INDEX["Spine"], :] += 0.5  # a joint above the hands and head moves their global rotation
    assert loss({"q_src": q, "q_pred": q2}) > 0
    # a rotation of 180° about x on one end effector: ||R_A − R_B||_F = sqrt(8) for that joint
    qa = identity_6d(1, 1, 22)
    rx = torch.diag(torch.tensor([1.0, -1.0, -1.0]))
    qb = qa.clone()
    qb[0, 0, JOINT_INDEX["LeftHand"]] = matrix_to_6d(rx)
    torch.testing.assert_close(loss({"q_src": qa, "q_pred": qb}), torch.tensor(8.0).sqrt() / len(END_EFFECTORS))


def test_ef_zero_gradient_at_identity_is_finite():
    loss = LOSSES.build("ef")
    q = rand_q().requires_grad_()
    loss({"q_src": q.detach(), "q_pred": q}).backward()
    assert torch.isfinite(q.grad).all()


def test_global_rotations_match_fk():
    from meshret.kinematics import forward_kinematics
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.skeleton import CANONICAL_PARENTS
    q = rand_q(1, 2)
    rot, _ = forward_kinematics(rotation_6d_to_matrix(q), torch.zeros(1, 2, 3), torch.randn(22, 3), CANONICAL_PARENTS)
    ids = [JOINT_INDEX[n] for n in END_EFFECTORS]
    torch.testing.assert_close(global_rotations(q, ids), rot[..., ids, :, :])


def test_dm():
    loss = LOSSES.build({"type": "dm"})
    f = random_field(2, 3, P=7)
    assert loss({"field_src": f, "field_pred": f}) == 0
    shifted = {g: FieldGroup(torch.cat([fg.values[..., :1] + 0.25, fg.values[..., 1:]], -1), fg.validity)
               for g, fg in f.items()}
    torch.testing.assert_close(loss({"field_src": f, "field_pred": shifted}), torch.tensor(0.25))
    l2 = LOSSES.build({"type": "dm", "norm": "l2"})
    torch.testing.assert_close(l2({"field_src": f, "field_pred": shifted}), torch.tensor(0.0625))


def test_adv_and_discriminator_loss():
    loss = LOSSES.build("adv")
    logits = torch.tensor([0.0, 0.0])
    torch.testing.assert_close(loss({"disc_fake_logits": logits}), torch.log(torch.tensor(2.0)))
    assert loss({"disc_fake_logits": torch.tensor([20.0])}) < 1e-6
    torch.testing.assert_close(discriminator_loss(logits, logits), 2 * torch.log(torch.tensor(2.0)))
    assert discriminator_loss(torch.tensor([20.0]), torch.tensor([-20.0])) < 1e-6


def test_unknown_kwarg_and_name_raise_config_error():
    with pytest.raises(ConfigError, match="wieght"):
        LOSSES.build({"type": "dmi", "wieght": 5})
    with pytest.raises(ConfigError, match="losses.dmi.eps_"):
        LossSet({"dmi": {"weight": 5, "eps_": 1}})
    with pytest.raises(ConfigError, match="did you mean"):
        LossSet({"dmii": 5})


def test_missing_ctx_key_names_it():
    with pytest.raises(ConfigError, match="disc_fake_logits"):
        LossSet({"adv": 1})({"q_src": rand_q()})


def test_lossset_total_and_logs():
    losses = LossSet(PAPER_LOSSES)
    assert {n: l.weight for n, l in losses.losses.items()} == {"rec": 1.0, "dmi": 5.0, "adv": 1.0, "ef": 1.0}
    assert losses.keys == {"q_pred", "q_src", "field_src", "field_pred", "disc_fake_logits"}
    q, f = rand_q(), random_field(2, 3)
    ctx = {"q_src": q, "q_pred": q, "field_src": f, "field_pred": f, "disc_fake_logits": torch.zeros(2)}
    total, logs = losses(ctx)
    torch.testing.assert_close(total, torch.tensor(-5.0 + float(torch.log(torch.tensor(2.0)))))
    torch.testing.assert_close(logs["dmi/weighted"], torch.tensor(-5.0))
    torch.testing.assert_close(logs["dmi"], torch.tensor(-1.0))
    assert set(logs) == {"rec", "rec/weighted", "dmi", "dmi/weighted", "adv", "adv/weighted", "ef", "ef/weighted",
                         "total"}
    # shorthand recipe nodes
    ls = LossSet({"rec": 2.0, "my_dm": {"type": "dm", "weight": 0.5}})
    assert ls.losses["rec"].weight == 2.0 and ls.losses["my_dm"].weight == 0.5
