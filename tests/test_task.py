"""The Lightning task's steps called directly on a tiny recipe: what they log against independent sums."""

import pytest
import torch

from meshret.metrics.inputs import ClipMetric
from meshret.registry import METRICS
from tests.conftest import TINY_DATA, TINY_MODEL


@METRICS.register("test_mean_joint_height")
class MeanJointHeight(ClipMetric):
    """A metric from outside meshret's own: the mean joint height (y) of the retargeted clips, cm."""

    needs = ("joints",)
    label, unit = "Joint height", "cm"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.add_state("total", default=torch.tensor(0.0, dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", default=torch.tensor(0), dist_reduce_fx="sum")

    def update_inputs(self, x):
        y = x.joints[..., 1].detach().double().cpu()
        self.total += y.sum()
        self.count += y.numel()

    def compute(self):
        return self.total / self.count if self.count else torch.tensor(0.0)


METRIC_NODE = "metrics=[mse,mse_lc,contact_error,penetration,jitter,test_mean_joint_height]"


class Recorder:
    """Stands in for ``LightningModule.log`` (no trainer here): name -> float."""

    def __init__(self):
        self.logged: dict[str, float] = {}

    def __call__(self, name, value, **kwargs):
        self.logged[name] = float(torch.as_tensor(value).detach())


@pytest.fixture(scope="module")
def tiny(tiny_data_root):
    from meshret.config import load_recipe, to_plain
    from meshret.data.build import make_datamodule

    torch.set_num_threads(1)
    recipe = to_plain(load_recipe("quickstart", [*TINY_DATA, *TINY_MODEL, METRIC_NODE]))
    dm = make_datamodule(recipe)
    dm.setup("fit")
    return recipe, dm


def _task(recipe, dm):
    from meshret.task import MeshRetTask

    task = MeshRetTask(recipe, bank=dm.bank)
    rec = Recorder()
    task.log = rec
    return task, rec


def test_training_step_logs_the_loss_it_steps_on_and_clips_through_lightning(tiny):
    recipe, dm = tiny
    task, rec = _task(recipe, dm)
    opt_g, opt_d = task.configure_optimizers()
    task.optimizers = lambda: (opt_g, opt_d)
    task.manual_backward = lambda loss: loss.backward()
    clips = []
    task.clip_gradients = lambda opt, gradient_clip_val=None, gradient_clip_algorithm=None: clips.append(
        (opt, gradient_clip_val, gradient_clip_algorithm))
    batch = next(iter(dm.train_dataloader()))
    torch.manual_seed(0)
    with torch.no_grad():
        expected, parts = task.losses(task.loss_context(batch))
    net0 = [p.detach().clone() for p in task.net.parameters()]
    disc0 = [p.detach().clone() for p in task.disc.parameters()]
    torch.manual_seed(0)  # the same dropout masks
    total = task.training_step(batch, 0)
    assert float(total) == pytest.approx(float(expected), rel=1e-5)
    assert rec.logged["train/loss"] == pytest.approx(float(expected), rel=1e-5)
    for k, v in parts.items():
        assert rec.logged[f"train/{k}"] == pytest.approx(float(v), rel=1e-5, abs=1e-7)
    assert "train/disc" in rec.logged
    # both networks stepped, each clipped through Lightning with the recipe's value
    assert any(not torch.equal(a, b) for a, b in zip(net0, task.net.parameters()))
    assert any(not torch.equal(a, b) for a, b in zip(disc0, task.disc.parameters()))
    clip = float(recipe["optim"]["grad_clip"])
    assert clip > 0 and clips == [(opt_g, clip, "norm"), (opt_d, clip, "norm")]


def test_validation_logs_pooled_metrics_equal_to_direct_sums(tiny):
    from meshret.kinematics import forward_kinematics
    from meshret.metrics.contact import contact_error
    from meshret.metrics.joints import joint_errors
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.sensors import pose_sensors
    from meshret.sensors.bones import BONE_INDEX
    from meshret.skeleton import CANONICAL_PARENTS, PART_INDEX

    recipe, dm = tiny
    task, rec = _task(recipe, dm)
    task.eval()
    split = task.val_split_names()[0]
    batches = list(dm.val_dataloader()[0])[:2]
    assert batches
    task.on_validation_epoch_start()
    err_sum, pairs, mse_sum, mse_n, y_sum, y_n = 0.0, 0, 0.0, 0, 0.0, 0
    # the paper layout's own bone table is the canonical one: the global indices pick the same sensors
    coords, parts = task.layout.coords(), task.layout.parts()
    hands = torch.isin(coords[:, 0].long(), torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]]))
    body = (parts != PART_INDEX["left_arm"]) & (parts != PART_INDEX["right_arm"])
    with torch.no_grad():
        for i, batch in enumerate(batches):
            out = task.validation_step(batch, i, 0)
            assert set(out) == {"q_pred", "root_pred"}
            # Copy: the source rotations on the target, the model's root
            src, tgt = (task.bank.select(batch[k]) for k in ("src", "tgt"))
            R = rotation_6d_to_matrix(batch["q_src"])
            posed_src = pose_sensors(src["sensors"], src["sensor_weights"], R, batch["root_src"], src["offsets"],
                                     CANONICAL_PARENTS)
            posed_copy = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R, out["root_pred"], tgt["offsets"],
                                      CANONICAL_PARENTS)
            for b in range(R.shape[0]):
                e, n = contact_error(posed_src[b, :, :, 0], posed_copy[b, :, :, 0], hands.nonzero()[:, 0],
                                     body.nonzero()[:, 0], src["sensor_valid"][b], tgt["sensor_valid"][b],
                                     float(src["arm_radius"][b]), float(tgt["arm_radius"][b]))
                err_sum += float(e) * n
                pairs += n
            _, p_all = forward_kinematics(R, out["root_pred"], tgt["offsets"][:, None], CANONICAL_PARENTS)
            y_sum += float(p_all[..., 1].double().sum())
            y_n += p_all[..., 1].numel()
            gt = batch["has_gt"]
            if gt.any():
                offs = tgt["offsets"][gt][:, None]
                _, p_gt = forward_kinematics(rotation_6d_to_matrix(batch["q_gt"][gt]), batch["root_gt"][gt], offs,
                                             CANONICAL_PARENTS)
                _, p_copy = forward_kinematics(R[gt], out["root_pred"][gt], offs, CANONICAL_PARENTS)
                e = joint_errors(p_copy, p_gt, tgt["height"][gt])
                mse_sum += float(e.double().sum())
                mse_n += e.numel()
        task.on_validation_epoch_end()
    logged = rec.logged
    expected_ce = err_sum / pairs if pairs else 0.0
    # pooled over contact pairs (not a mean of per-batch means)
    assert logged[f"val/{split}/contact_error_copy"] == pytest.approx(expected_ce, rel=1e-4, abs=1e-7)
    assert logged["val/contact_error_copy"] == pytest.approx(expected_ce, rel=1e-4, abs=1e-7)  # one split fed
    assert "val/contact_error" in logged and "val/loss" in logged
    if mse_n:
        assert logged["val/mse_copy"] == pytest.approx(mse_sum / mse_n, rel=1e-4)
    assert not any("penetration" in k for k in logged)  # evaluate-only: the bank holds no meshes
    # the recipe's plugin metric reaches validation
    assert logged["val/test_mean_joint_height_copy"] == pytest.approx(y_sum / y_n, rel=1e-5)


def test_a_plugin_metric_reaches_the_evaluation_table_too(tiny):
    from meshret.evaluate import EVAL_FPS, MetricGeometry, columns, pair_rows
    from meshret.metrics import joint_positions
    from meshret.motion import Motion
    from meshret.rotations import rotation_6d_to_matrix

    recipe, dm = tiny
    assert [k for k, _, _ in columns(recipe["metrics"])][-1] == "test_mean_joint_height"
    clip = dm.library.clips[0]
    body = dm.library.characters[clip.character]
    motion = Motion(clip.root, clip.rotations, clip.fps).resample(EVAL_FPS)
    rows = pair_rows(motion, body, body, {"Copy": motion}, gt=motion, geometry=MetricGeometry("paper"),
                     penetration_stride=50, metrics=recipe["metrics"])
    joints = joint_positions(body, rotation_6d_to_matrix(motion.rotations), motion.root)
    assert rows["Copy"]["test_mean_joint_height"]["value"] == pytest.approx(float(joints[..., 1].mean()), rel=1e-5)
    assert rows["Copy"]["test_mean_joint_height"]["n"] == joints[..., 1].numel()
    assert rows["Copy"]["mse"]["value"] == pytest.approx(0.0, abs=1e-8)  # the clip is its own ground truth
