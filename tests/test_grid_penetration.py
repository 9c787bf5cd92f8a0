"""The distance-grid penetration term (meshret.losses.grid_penetration) against libigl's exact signed
distance to the posed body, which does not use the grid; and its gradient, batching and invariance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from meshret.kinematics import forward_kinematics, skinning_transforms
from meshret.losses import GridPenetrationLoss
from meshret.rotations import matrix_to_6d, rotation_6d_to_matrix
from meshret.sensors import pose_sensors
from meshret.sensors.samples import stack_samples
from meshret.skeleton import CANONICAL_PARENTS
from tests.test_body_sdf import _arms_into_the_belly

MARGIN = 0.5


@pytest.fixture(scope="module")
def bodies():
    from meshret.body_sdf import body_sdf
    from meshret.procedural.bodies import make_character

    chars = [make_character("average", seed=0, name="a"), make_character("obese", seed=3, name="b")]
    samples = stack_samples(chars, n_arm=96, n_body=32, seed=0)
    return chars, samples, [body_sdf(c) for c in chars]


def _ctx(chars, samples, grids, targets, q, root):
    """The context the task builds (MeshRetTask.loss_context) for items on bank characters ``targets``."""
    idx = torch.tensor(targets)
    offsets = torch.stack([chars[k].skeleton.offsets for k in targets])
    rest = torch.stack([chars[k].rest_joints for k in targets])
    R = rotation_6d_to_matrix(q)
    fk = forward_kinematics(R, root, offsets[:, None], CANONICAL_PARENTS)
    posed = pose_sensors(samples.rows[idx], samples.weights[idx], R, root, offsets, CANONICAL_PARENTS, global_transforms=fk)
    radius = torch.tensor([float(chars[k].arm_radius) for k in targets])
    return {"posed_samples_pred": posed, "samples_n_arm": samples.n_arm, "skin_pred": skinning_transforms(*fk, rest[:, None]),
            "body_grids": grids, "batch": {"tgt": idx}, "tgt": {"arm_radius": radius}}, posed


def _exact_penalty(ch, posed_arm: torch.Tensor, R, root, radius: float) -> torch.Tensor:
    """(T,) ``mean(relu(margin − d)²) / R²`` per frame with ``d`` libigl's signed distance (cm, negative
    inside, signed by the fast winding number) to the posed, capped body surface."""
    import igl

    from meshret.metrics.penetration import split_body
    from meshret.metrics.posing import pose_vertices

    split = split_body(ch.faces, ch.parts, ch.vertices)
    verts = pose_vertices(ch, R, root)
    faces = split.faces.numpy().astype(np.int64)
    out = []
    for t in range(posed_arm.shape[0]):
        V = split.extend(verts[t:t + 1])[0].double().numpy()
        d, _, _, _ = igl.signed_distance(posed_arm[t].double().numpy(), V, faces,
                                         sign_type=igl.SIGNED_DISTANCE_TYPE_FAST_WINDING_NUMBER)
        d = torch.tensor(d, dtype=torch.float32)
        out.append(torch.relu(MARGIN - d).pow(2).mean() / radius ** 2)
    return torch.stack(out)


def test_grid_penalty_matches_the_exact_distance_and_grows_with_depth(bodies):
    chars, samples, grids = bodies
    R, root = _arms_into_the_belly(8)
    q = matrix_to_6d(R)[:, None]  # 8 items of one frame, the arms deeper and deeper in the belly
    loss = GridPenetrationLoss(margin=MARGIN)
    for k, ch in enumerate(chars):
        per_pose = torch.stack([loss(_ctx(chars, samples, grids, [k], q[i:i + 1], root[i:i + 1, None])[0])
                                for i in range(8)])
        _, posed = _ctx(chars, samples, grids, [k] * 8, q, root[:, None])
        exact = _exact_penalty(ch, posed[:, 0, :samples.n_arm, 0], R, root, float(ch.arm_radius))
        assert exact[-1] > 2.4 * exact[0]  # the poses do sink the arms, on both bodies
        rel = (per_pose - exact).abs() / exact
        # the grid is exact where skinning is rigid; at the armpit the pieces' union and the skinned mesh part
        assert rel[-3:].max() < 0.15 and rel.mean() < 0.35, (k, per_pose, exact)
        assert per_pose[-1] > 2.4 * per_pose[0]


def test_gradient_step_takes_the_arms_out(bodies):
    chars, samples, grids = bodies
    R, root = _arms_into_the_belly(8)
    q = matrix_to_6d(R[-2:])[:, None].clone().requires_grad_(True)  # two deep poses, on the heavier body
    loss = GridPenetrationLoss(margin=MARGIN)
    ctx, _ = _ctx(chars, samples, grids, [1, 1], q, root[-2:, None])
    before = loss(ctx)
    (grad,) = torch.autograd.grad(before, q)
    assert grad.abs().sum() > 0
    with torch.no_grad():
        q2 = q - 0.5 * grad / grad.norm()
        ctx2, posed2 = _ctx(chars, samples, grids, [1, 1], q2, root[-2:, None])
        after = loss(ctx2)
        _, posed1 = _ctx(chars, samples, grids, [1, 1], q.detach(), root[-2:, None])
    assert after < 0.8 * before
    exact1 = _exact_penalty(chars[1], posed1[:, 0, :samples.n_arm, 0], R[-2:], root[-2:], float(chars[1].arm_radius))
    exact2 = _exact_penalty(chars[1], posed2[:, 0, :samples.n_arm, 0], rotation_6d_to_matrix(q2[:, 0]), root[-2:],
                            float(chars[1].arm_radius))
    assert exact2.mean() < 0.8 * exact1.mean()  # out of the real body too, not only the grid's


def test_each_item_reads_its_own_target_and_a_rigid_motion_changes_nothing(bodies):
    import roma

    chars, samples, grids = bodies
    R, root = _arms_into_the_belly(6)
    q = matrix_to_6d(R)[:, None]
    targets = [0, 1, 0, 1, 1, 0]
    loss = GridPenetrationLoss(margin=MARGIN)
    both, _ = _ctx(chars, samples, grids, targets, q, root[:, None])
    alone = torch.stack([loss(_ctx(chars, samples, grids, [t], q[k:k + 1], root[k:k + 1, None])[0])
                         for k, t in enumerate(targets)])
    assert torch.allclose(loss(both), alone.mean(), rtol=1e-5)
    assert not torch.allclose(alone[0], loss(_ctx(chars, samples, grids, [1], q[:1], root[:1, None])[0]))
    # the whole character turned and moved: the same body around the same arms
    turn = roma.rotvec_to_rotmat(torch.tensor([0.3, math.radians(120.0), -0.2]))
    R2 = R.clone()
    R2[:, 0] = turn @ R[:, 0]
    root2 = root @ turn.T + torch.tensor([40.0, 5.0, -70.0])
    moved, _ = _ctx(chars, samples, grids, targets, matrix_to_6d(R2)[:, None], root2[:, None])
    assert torch.allclose(loss(moved), loss(both), rtol=2e-3, atol=1e-6)


def test_the_task_feeds_each_item_its_targets_grid(tiny_data_root):
    """Through MeshRetTask.loss_context: the term the task computes is the one of the prediction posed
    independently on each item's own target (the bank's grids in bank order, the sample frame stride)."""
    from meshret.config import load_recipe, to_plain
    from meshret.data.datamodule import collate
    from meshret.task import MeshRetTask
    from meshret.training import make_datamodule
    from tests.conftest import TINY_DATA

    data = ["data.dataset.type=procedural"] + [("+" + x) if x.startswith("data.dataset.") else x for x in TINY_DATA]
    recipe = to_plain(load_recipe("pretrained", [*data, "data.p_same=0.0", "data.split.unseen_characters=0.0",
                                                 "data.split.unseen_motions=0.0", "init_weights=null",
                                                 "+losses.grid_penetration={type: grid_penetration, weight: 1.0}",
                                                 "samples.n_arm=48", "samples.n_body=64"]))
    dm = make_datamodule(recipe)
    dm.setup("fit")
    task = MeshRetTask(recipe)
    task.bank = dm.bank
    assert task.needs_grids and task.body_grids is None
    chars = [dm.library.characters[n] for n in dm.bank.names]
    task.attach_characters(chars)
    assert len(task.body_grids) == len(chars)
    batch = collate([dm.train_set[i] for i in range(6)])
    with torch.no_grad():
        torch.nn.init.normal_(task.net.head.weight, std=0.05)  # a prediction that is not Copy
    ctx = task.loss_context(batch)
    value = task.losses.losses["grid_penetration"](ctx)
    grads = torch.autograd.grad(value, [p for p in task.net.parameters() if p.requires_grad], allow_unused=True)
    assert any(g is not None and g.abs().sum() > 0 for g in grads)
    stride = int(recipe["samples_frame_stride"])
    expected, _ = _ctx(chars, task.samples, task.body_grids, batch["tgt"].tolist(), ctx["q_pred"][:, ::stride].detach(),
                       ctx["root_pred"][:, ::stride].detach())
    assert torch.allclose(value.detach(), GridPenetrationLoss(margin=0.5)(expected), rtol=1e-4, atol=1e-7)


def test_the_vertex_recipe_gives_the_task_arm_samples_on_arm_vertices():
    """``pretrained_grid_vertex`` (``samples.arm_by: vertex``): the task's arm samples lie on arm vertices
    of each character, with their skin weights (the push-out then weighs a body part by its vertices, as
    the penetration metric does)."""
    from meshret import samples
    from meshret.config import load_recipe, to_plain
    from meshret.skeleton import ARM_PARTS
    from meshret.task import MeshRetTask

    recipe = to_plain(load_recipe("pretrained_grid_vertex", ["init_weights=null", "samples.n_arm=40",
                                                             "samples.n_body=16"]))
    task = MeshRetTask(recipe)
    chars = [samples.character("skinny"), samples.character("obese")]
    task.attach_characters(chars)
    for c, rows, w in zip(chars, task.samples.rows, task.samples.weights):
        d = torch.cdist(rows[:40, 0].double(), c.vertices.double())
        nearest = d.argmin(1)
        assert float(d.min(1).values.max()) < 1e-4
        assert bool(torch.isin(c.parts[nearest], torch.tensor(ARM_PARTS)).all())
        assert torch.allclose(w[:40], c.weights[nearest], atol=1e-6)
