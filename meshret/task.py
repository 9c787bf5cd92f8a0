"""The Lightning task: MeshRet's unsupervised training scheme (paper §3.4), assembled from a recipe.

Each step: pose the source's sensors with its motion (sensor FK), select the DMI pairs on the source
(M_src), compute D_A; the network predicts Q̂_B for the target body; pose the target's sensors with
Q̂_B and compute D̂_B on the same pairs minus the target's invalid sensors (M_tgt). The generator is
trained on the recipe's weighted losses (rec, dmi, adv, ef, or dm for the ablation) and the motion
discriminator on real (source) against retargeted rotations, with manual optimisation of the two.

Template hooks let a variant change one part without rewriting the step: :meth:`configure_models`,
:meth:`configure_field`, :meth:`configure_losses`, :meth:`configure_metrics`, :meth:`loss_context`.
Checkpoints hold plain containers only (the recipe under ``meshret.recipe``) so
``torch.load(path, weights_only=True)`` reads them.
"""

from __future__ import annotations

import lightning as L
import torch
from torchmetrics import MeanMetric

from .version import __version__
from .bank import CharacterBank
from .data.splits import SPLITS
from .kinematics import forward_kinematics
from .losses import LossSet
from .losses.adversarial import discriminator_loss
from .metrics.inputs import MetricInputs, build_metrics, merged
from .inference import CHECKPOINT_FORMAT, build_field, build_layout, build_net, copy_pose_inputs, forward_pass
from .registry import DISCRIMINATORS
from .rotations import rotation_6d_to_matrix
from .sensors import pose_sensors
from .skeleton import CANONICAL_PARENTS

__all__ = ["CHECKPOINT_FORMAT", "MeshRetTask"]


def _geometry(bank: CharacterBank, idx: torch.Tensor, device) -> dict:
    return {k: v.to(device) for k, v in bank.select(idx).items()}


class MeshRetTask(L.LightningModule):
    """Train a MeshRet retargeter.

    Args:
        recipe: the resolved recipe as plain containers (``model``, ``discriminator``, ``field``,
            ``layout``, ``losses``, ``optim`` nodes are read).
        bank: the character bank (set later by :meth:`setup` from the DataModule when not given).
    """

    def __init__(self, recipe: dict, bank: CharacterBank | None = None):
        super().__init__()
        self.recipe = recipe
        self.save_hyperparameters({"recipe": recipe})
        self.automatic_optimization = False
        self.bank = bank
        self.layout = build_layout(recipe)
        self.configure_field()
        self.configure_models()
        self.configure_losses()
        self.configure_metrics()
        self.register_buffer("coords", self.layout.coords().float(), persistent=False)
        self.register_buffer("parts", self.layout.parts().long(), persistent=False)

    # -- template hooks -------------------------------------------------------------------------------
    def configure_field(self) -> None:
        self.field = build_field(self.recipe, self.layout)

    def configure_models(self) -> None:
        self.net = build_net(self.recipe, self.field)
        self.disc = DISCRIMINATORS.build(self.recipe["discriminator"], path="discriminator")

    def configure_losses(self) -> None:
        self.losses = LossSet(self.recipe["losses"])
        #: D̂_B is computed only when some loss reads it (the light recipe's losses do not)
        self.needs_field_pred = "field_pred" in self.losses.keys
        #: surface samples of every bank character, when a loss reads them (see attach_characters)
        #: the network's own stage pushes the arms out from the targets' samples (meshret.nets.placed)
        self.net_reads_samples = bool(getattr(self.net, "reads_samples", False))
        self.needs_samples = "posed_samples_pred" in self.losses.keys or self.net_reads_samples
        self.samples = None
        #: the bank characters' distance grids (meshret.body_sdf), when a loss reads them (grid_penetration)
        self.needs_grids = "body_grids" in self.losses.keys
        self.body_grids = None

    def attach_characters(self, characters) -> None:
        """Surface samples (:mod:`meshret.sensors.samples`) of the bank's characters, in bank order, and
        their distance grids (:func:`meshret.body_sdf.body_sdf`, cached on disk) when a loss reads them."""
        from .sensors.samples import stack_samples

        characters = list(characters)
        node = dict(self.recipe.get("samples") or {})
        self.samples = stack_samples(characters, **node)
        if self.needs_grids:
            from .body_sdf import body_sdf

            self.body_grids = [body_sdf(c) for c in characters]

    def configure_metrics(self) -> None:
        """The recipe's ``metrics:`` (:mod:`meshret.metrics.inputs`) that validation can feed: those
        needing posed meshes (``penetration``) are left to ``meshret evaluate`` (the bank holds no
        meshes). Contact sensors: the hands and the non-arm parts, by bone name in the layout."""
        self._hand_sensors, self._body_sensors = self.layout.contact_groups()
        built = build_metrics(self.recipe.get("metrics"))
        self.val_metric_names = [k for k, m in built.items() if m.accepts(self.VALIDATION_INPUTS)]

    # -- setup ----------------------------------------------------------------------------------------
    def setup(self, stage=None) -> None:
        dm = self.trainer.datamodule if self.trainer is not None else None
        if self.bank is None and dm is not None:
            self.bank = dm.bank
        if self.needs_samples and self.samples is None and dm is not None:
            self.attach_characters(dm.library.characters[n] for n in self.bank.names)

    def val_split_names(self) -> list[str]:
        dm = getattr(self.trainer, "datamodule", None) if self._trainer is not None else None
        return dm.val_split_names() if dm is not None and hasattr(dm, "val_split_names") else list(SPLITS)

    # -- the forward pass -----------------------------------------------------------------------------
    def retarget(self, q_src, root_src, src: dict, tgt: dict, place: bool = True, q_base=None):
        """Q̂_B for a batch. Returns the network output and the source field pieces
        (:func:`meshret.inference.forward_pass`; ``place`` and ``q_base`` as there)."""
        return forward_pass(self.field, self.net, self.coords, self.parts, q_src, root_src, src, tgt, place, q_base)

    def copy_pose_inputs(self, q_src, R_src, root_src, src: dict, tgt: dict, posed_src, selection) -> dict:
        """What a network that corrects Copy reads (:func:`meshret.inference.copy_pose_inputs`)."""
        return copy_pose_inputs(self.field, self.coords, R_src, root_src, src, tgt, posed_src, selection)

    def loss_context(self, batch) -> dict:
        dev = batch["q_src"].device
        src, tgt = _geometry(self.bank, batch["src"], dev), _geometry(self.bank, batch["tgt"], dev)
        if self.net_reads_samples:  # a stage inside the network pushes the arms out
            tgt = {**tgt, "samples": self._target_samples(batch["tgt"], dev)}
        # a network after the arm placement (reads_base_pose) corrects the item's placed pose; the losses
        # that read "q_src" as the pose to stay near (rec, smooth) then read that pose
        q_base = batch.get("q_base") if getattr(self.net, "reads_base_pose", False) else None
        first = getattr(self.net, "first_pass", None)
        if callable(first):  # a second pass (meshret.nets.two_pass) corrects the frozen first pass's output
            with torch.no_grad():
                q_base = self._first_pass(first(), batch["q_src"], batch["root_src"], src, tgt)
        out, posed_src, selection, field_src = self.retarget(batch["q_src"], batch["root_src"], src, tgt,
                                                             q_base=q_base)
        R_pred = rotation_6d_to_matrix(out["q"])
        posed_pred = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R_pred, out["root"], tgt["offsets"],
                                  CANONICAL_PARENTS)
        field_pred = self.field.compute(posed_pred, selection, tgt["sensor_valid"], src["sensor_valid"], self.coords,
                                        height=tgt["height"]) if self.needs_field_pred else None
        from .kinematics import forward_kinematics

        R_src = rotation_6d_to_matrix(batch["q_src"])
        _, joints_src = forward_kinematics(R_src, batch["root_src"], src["offsets"][:, None], CANONICAL_PARENTS)
        _, joints_pred = forward_kinematics(R_pred, out["root"], tgt["offsets"][:, None], CANONICAL_PARENTS)
        extra = {}
        if "posed_samples_pred" in self.losses.keys:
            rows, weights, _ = self._target_samples(batch["tgt"], dev)
            stride = int(self.recipe.get("samples_frame_stride", 2))
            R_s, root_s = R_pred[:, ::stride], out["root"][:, ::stride]
            fk_s = forward_kinematics(R_s, root_s, tgt["offsets"][:, None], CANONICAL_PARENTS)
            extra = {"posed_samples_pred": pose_sensors(rows, weights, R_s, root_s, tgt["offsets"], CANONICAL_PARENTS,
                                                        global_transforms=fk_s),
                     "samples_n_arm": self.samples.n_arm}
            if self.needs_grids:
                from .kinematics import skinning_transforms

                if self.body_grids is None:
                    from .errors import ConfigError

                    raise ConfigError("losses.grid_penetration reads the targets' distance grids; "
                                      "call task.attach_characters(...) first")
                if self.body_grids[0].sdf.device != dev:  # e.g. a GPU run: the grids follow the batch once
                    from .body_sdf import BodySDF

                    self.body_grids = [BodySDF.from_dict({k: v.to(dev) for k, v in g.to_dict().items()})
                                       for g in self.body_grids]
                extra["skin_pred"] = skinning_transforms(*fk_s, tgt["rest_joints"][:, None])
                extra["body_grids"] = self.body_grids
        return {**extra, "q_src": batch["q_src"] if q_base is None else q_base, "q_pred": out["q"], "root_pred": out["root"], "field_src": field_src,
                "joints_src": joints_src, "joints_pred": joints_pred, "batch": batch,
                "field_pred": field_pred, "posed_src": posed_src, "posed_pred": posed_pred, "src": src, "tgt": tgt, "sensor_parts": self.parts,
                "contact_groups": (self._hand_sensors.to(dev), self._body_sensors.to(dev)),
                "disc_fake_logits": self.disc(out["q"])}

    def _first_pass(self, net, q_src, root_src, src: dict, tgt: dict) -> torch.Tensor:
        """(B, T, 22, 6) ``net``'s output on the batch (no output stage)."""
        return forward_pass(self.field, net, self.coords, self.parts, q_src, root_src, src, tgt, False)[0]["q"]

    def _target_samples(self, tgt_idx, dev) -> tuple:
        """``(rows (B, P, 4, 3), weights (B, P, 22), n_arm)``: the batch targets' surface samples."""
        if self.samples is None:
            from .errors import ConfigError

            raise ConfigError("surface samples are read (by a loss or the network's stage); "
                              "call task.attach_characters(...) first")
        idx = tgt_idx.long().cpu()
        return self.samples.rows[idx].to(dev), self.samples.weights[idx].to(dev), self.samples.n_arm

    # -- training -------------------------------------------------------------------------------------
    def training_step(self, batch, batch_idx):
        opt_g, opt_d = self.optimizers()
        ctx = self.loss_context(batch)
        total, parts = self.losses(ctx)
        opt_g.zero_grad()
        self.manual_backward(total)
        self._clip(opt_g)
        opt_g.step()
        d_loss = discriminator_loss(self.disc(batch["q_src"]), self.disc(ctx["q_pred"].detach()))
        opt_d.zero_grad()
        self.manual_backward(d_loss)
        self._clip(opt_d)
        opt_d.step()
        B = batch["q_src"].shape[0]
        self.log("train/loss", total, prog_bar=True, batch_size=B)
        self.log("train/disc", d_loss, batch_size=B)
        for k, v in parts.items():
            self.log(f"train/{k}", v, batch_size=B)
        return total

    def _clip(self, opt):
        val = float(self.recipe.get("optim", {}).get("grad_clip", 0) or 0)
        if val:  # through Lightning: unscales first under mixed precision
            self.clip_gradients(opt, gradient_clip_val=val, gradient_clip_algorithm="norm")

    def configure_optimizers(self):
        o = self.recipe.get("optim", {})
        betas = tuple(o.get("betas", (0.9, 0.999)))
        opt_g = torch.optim.Adam(self.net.parameters(), lr=float(o.get("lr", 1e-4)), betas=betas)
        opt_d = torch.optim.Adam(self.disc.parameters(), lr=float(o.get("disc_lr", o.get("lr", 1e-4))), betas=betas)
        return [opt_g, opt_d]

    # -- validation -----------------------------------------------------------------------------------
    #: validation rows: the network's output ("") and Copy ("_copy", the source rotations on the target)
    VAL_ROWS = ("", "_copy")
    #: what :meth:`metric_inputs` provides (ground truth where the batch has it; no posed meshes)
    VALIDATION_INPUTS = frozenset({"joints", "height", "fps", "joints_gt", "has_gt", "src_sensors", "tgt_sensors",
                                   "observers", "targets", "valid_src", "valid_tgt", "radius_src", "radius_tgt"})

    def on_validation_epoch_start(self) -> None:
        names = self.val_split_names()
        self._val_losses: dict[tuple[str, str], MeanMetric] = {}
        self._val_metrics = {(s, row): build_metrics(self.recipe.get("metrics")) for s in names for row in self.VAL_ROWS}
        for group in self._val_metrics.values():
            for k in [k for k in group if k not in self.val_metric_names]:
                del group[k]
            for m in group.values():
                m.to(self.device)

    def _val_loss(self, split: str, key: str, value, weight: int) -> None:
        m = self._val_losses.get((split, key))
        if m is None:
            m = self._val_losses[(split, key)] = MeanMetric().to(self.device)
        m.update(torch.as_tensor(value, dtype=torch.float32, device=self.device).detach(), weight)

    def metric_inputs(self, batch, ctx: dict, q: torch.Tensor, posed: torch.Tensor) -> MetricInputs:
        """The batch's retargeted clips (rotations ``q`` (B, T, 22, 6), posed target sensors) for the metrics."""
        tgt, src = ctx["tgt"], ctx["src"]
        offs = tgt["offsets"][:, None]
        _, joints = forward_kinematics(rotation_6d_to_matrix(q), ctx["root_pred"], offs, CANONICAL_PARENTS)
        joints_gt = None
        if batch["has_gt"].any():
            _, joints_gt = forward_kinematics(rotation_6d_to_matrix(batch["q_gt"]), batch["root_gt"], offs,
                                              CANONICAL_PARENTS)
        return MetricInputs(joints=joints, height=tgt["height"], fps=30.0, joints_gt=joints_gt, has_gt=batch["has_gt"],
                            src_sensors=ctx["posed_src"][:, :, :, 0], tgt_sensors=posed[:, :, :, 0],  # (B, T, S, 3)
                            observers=self._hand_sensors, targets=self._body_sensors, valid_src=src["sensor_valid"],
                            valid_tgt=tgt["sensor_valid"], radius_src=src["arm_radius"], radius_tgt=tgt["arm_radius"])

    def validation_step(self, batch, batch_idx, dataloader_idx=0):
        split = self.val_split_names()[dataloader_idx]
        ctx = self.loss_context(batch)
        total, parts = self.losses(ctx)
        B = batch["q_src"].shape[0]
        self._val_loss(split, "loss", total, B)
        for k, v in parts.items():
            if "/" not in k and k != "total":
                self._val_loss(split, k, v, B)
        tgt = ctx["tgt"]
        posed_copy = pose_sensors(tgt["sensors"], tgt["sensor_weights"], rotation_6d_to_matrix(batch["q_src"]),
                                  ctx["root_pred"], tgt["offsets"], CANONICAL_PARENTS)
        for row, q, posed in (("", ctx["q_pred"], ctx["posed_pred"]), ("_copy", batch["q_src"], posed_copy)):
            inputs = self.metric_inputs(batch, ctx, q, posed)
            for metric in self._val_metrics[(split, row)].values():
                if metric.accepts(inputs):
                    metric.feed(inputs)
        return {"q_pred": ctx["q_pred"], "root_pred": ctx["root_pred"]}

    def on_validation_epoch_end(self) -> None:
        """``val/<split>/<key>`` per split and ``val/<key>`` pooled over the splits. ``compute`` sums the
        torchmetrics states over processes (every mean weighted by what it averages over), so the
        values are logged as they are, without ``sync_dist``."""
        over: dict[str, list] = {}
        for (split, key), m in sorted(self._val_losses.items()):
            self.log(f"val/{split}/{key}", m.compute())
            over.setdefault(key, []).append(m)
        for (split, row), group in sorted(self._val_metrics.items()):
            for name, m in group.items():
                if m.seen():
                    self.log(f"val/{split}/{name}{row}", m.compute())
                over.setdefault(f"{name}{row}", []).append(m)
        for key, ms in over.items():
            m = merged(ms)
            if not hasattr(m, "seen") or m.seen():
                self.log(f"val/{key}", m.compute(), prog_bar=key == "contact_error")

    # -- checkpoints ----------------------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["meshret"] = {"format": CHECKPOINT_FORMAT, "version": __version__, "recipe": self.recipe}
