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

from . import __version__
from .data.bank import CharacterBank
from .data.splits import SPLITS
from .losses import LossSet
from .losses.adversarial import discriminator_loss
from .registry import DISCRIMINATORS, ENCODERS, FIELDS, SENSOR_LAYOUTS
from .rotations import rotation_6d_to_matrix
from .sensors import pose_sensors
from .sensors.bones import BONE_INDEX
from .skeleton import CANONICAL_PARENTS, PART_INDEX

CHECKPOINT_FORMAT = 1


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
        self.layout = SENSOR_LAYOUTS.build(recipe.get("layout", "paper"), path="layout")
        self.configure_field()
        self.configure_models()
        self.configure_losses()
        self.configure_metrics()
        self.register_buffer("coords", self.layout.coords().float(), persistent=False)
        self.register_buffer("parts", self.layout.parts().long(), persistent=False)

    # -- template hooks -------------------------------------------------------------------------------
    def configure_field(self) -> None:
        self.field = FIELDS.build(self.recipe["field"], path="field", layout=self.layout)

    def configure_models(self) -> None:
        node = dict(self.recipe["model"])
        node.setdefault("field_dim", self.field.dim)
        node.setdefault("groups", list(self.field.groups))
        self.net = ENCODERS.build(node, path="model")
        self.disc = DISCRIMINATORS.build(self.recipe["discriminator"], path="discriminator")

    def configure_losses(self) -> None:
        self.losses = LossSet(self.recipe["losses"])
        #: D̂_B is computed only when some loss reads it (the light recipe's losses do not)
        self.needs_field_pred = "field_pred" in self.losses.keys
        #: surface samples of every bank character, when a loss reads them (see attach_characters)
        self.needs_samples = "posed_samples_pred" in self.losses.keys
        self.samples = None

    def attach_characters(self, characters) -> None:
        """Surface samples (:mod:`meshret.sensors.samples`) of the bank's characters, in bank order."""
        from .sensors.samples import stack_samples

        node = dict(self.recipe.get("samples") or {})
        self.samples = stack_samples(list(characters), **node)

    def configure_metrics(self) -> None:
        hands = torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]])
        coords = self.layout.coords()
        parts = self.layout.parts()
        hand = torch.isin(coords[:, 0].long(), hands)
        arms = (parts == PART_INDEX["left_arm"]) | (parts == PART_INDEX["right_arm"])
        self._hand_sensors = hand.nonzero()[:, 0]
        self._body_sensors = (~arms).nonzero()[:, 0]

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
    def retarget(self, q_src, root_src, src: dict, tgt: dict):
        """Q̂_B for a batch. Returns the network output and the source field pieces."""
        R_src = rotation_6d_to_matrix(q_src)
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], R_src, root_src, src["offsets"], CANONICAL_PARENTS)
        selection = self.field.select(posed_src, src["sensor_valid"], self.parts)
        field_src = self.field.compute(posed_src, selection, src["sensor_valid"], tgt["sensor_valid"], self.coords,
                                       height=src["height"])
        if hasattr(self.field, "clean_source"):
            field_src = self.field.clean_source(field_src, posed_src, src["arm_radius"])
        extra = self.copy_pose_inputs(q_src, R_src, root_src, src, tgt, posed_src, selection) \
            if getattr(self.net, "reads_copy_pose", False) else {}
        out = self.net(q_src, root_src, field_src, src["sensors"], src["sensor_valid"], tgt["sensors"],
                       tgt["sensor_valid"], self.coords, self.parts, src["height"], tgt["height"], src["hip_height"],
                       tgt["hip_height"], **extra)
        return out, posed_src, selection, field_src

    def copy_pose_inputs(self, q_src, R_src, root_src, src: dict, tgt: dict, posed_src, selection) -> dict:
        """What a network that corrects Copy reads (``reads_copy_pose``): Copy's posed target sensors and
        their field on the source's pairs, both characters' joint positions and the hips' rotation."""
        from .kinematics import forward_kinematics
        from .nets.retargeter import retarget_root

        root_copy = retarget_root(root_src, src["hip_height"], tgt["hip_height"])
        posed_copy = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R_src, root_copy, tgt["offsets"],
                                  CANONICAL_PARENTS)
        field_copy = self.field.compute(posed_copy, selection, tgt["sensor_valid"], src["sensor_valid"], self.coords,
                                        height=tgt["height"])
        g_src, j_src = forward_kinematics(R_src, root_src, src["offsets"][:, None], CANONICAL_PARENTS)
        _, j_copy = forward_kinematics(R_src, root_copy, tgt["offsets"][:, None], CANONICAL_PARENTS)
        return {"posed_src": posed_src, "posed_copy": posed_copy, "field_copy": field_copy, "joints_src": j_src,
                "joints_copy": j_copy, "hips_rotation": g_src[:, :, 0], "radius_src": src["arm_radius"],
                "radius_tgt": tgt["arm_radius"]}

    def loss_context(self, batch) -> dict:
        dev = batch["q_src"].device
        src, tgt = _geometry(self.bank, batch["src"], dev), _geometry(self.bank, batch["tgt"], dev)
        out, posed_src, selection, field_src = self.retarget(batch["q_src"], batch["root_src"], src, tgt)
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
        if self.needs_samples:
            if self.samples is None:
                from .errors import ConfigError

                raise ConfigError("losses: a loss reads surface samples; call task.attach_characters(...) first")
            idx = batch["tgt"].long().cpu()
            stride = int(self.recipe.get("samples_frame_stride", 2))
            rows, weights = self.samples.rows[idx].to(dev), self.samples.weights[idx].to(dev)
            extra = {"posed_samples_pred": pose_sensors(rows, weights, R_pred[:, ::stride], out["root"][:, ::stride],
                                                        tgt["offsets"], CANONICAL_PARENTS),
                     "samples_n_arm": self.samples.n_arm}
        return {**extra, "q_src": batch["q_src"], "q_pred": out["q"], "root_pred": out["root"], "field_src": field_src,
                "joints_src": joints_src, "joints_pred": joints_pred, "batch": batch,
                "field_pred": field_pred, "posed_src": posed_src, "posed_pred": posed_pred, "src": src, "tgt": tgt, "sensor_parts": self.parts,
                "sensor_coords": self.coords,
                "disc_fake_logits": self.disc(out["q"])}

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
        if val:
            params = [p for g in opt.param_groups for p in g["params"] if p.grad is not None]
            torch.nn.utils.clip_grad_norm_(params, val)

    def configure_optimizers(self):
        o = self.recipe.get("optim", {})
        betas = tuple(o.get("betas", (0.9, 0.999)))
        opt_g = torch.optim.Adam(self.net.parameters(), lr=float(o.get("lr", 1e-4)), betas=betas)
        opt_d = torch.optim.Adam(self.disc.parameters(), lr=float(o.get("disc_lr", o.get("lr", 1e-4))), betas=betas)
        return [opt_g, opt_d]

    # -- validation -----------------------------------------------------------------------------------
    def on_validation_epoch_start(self) -> None:
        self._val_acc: dict[str, list[float]] = {}

    def _accumulate(self, key: str, total: float, count: float) -> None:
        acc = self._val_acc.setdefault(key, [0.0, 0.0])
        acc[0] += total
        acc[1] += count

    def contact_error_batch(self, posed_src, posed_tgt, src: dict, tgt: dict) -> tuple[float, int]:
        """Summed appendix-B contact error and pair count over a batch (hand sensors vs body sensors)."""
        from .metrics.contact import contact_error

        err_sum, n_sum = 0.0, 0
        for b in range(posed_src.shape[0]):
            err, n = contact_error(posed_src[b, :, :, 0], posed_tgt[b, :, :, 0], self._hand_sensors, self._body_sensors,
                                   src["sensor_valid"][b], tgt["sensor_valid"][b], src["arm_radius"][b],
                                   tgt["arm_radius"][b])
            err_sum += float(err) * int(n)
            n_sum += int(n)
        return err_sum, n_sum

    def validation_step(self, batch, batch_idx, dataloader_idx=0):
        split = self.val_split_names()[dataloader_idx]
        ctx = self.loss_context(batch)
        total, parts = self.losses(ctx)
        B = batch["q_src"].shape[0]
        if batch_idx == 0 and dataloader_idx == 0:
            self._val_clip = {k: batch[k][0].detach().cpu() for k in ("src", "tgt", "q_src", "root_src")}
            self._val_clip.update(q_pred=ctx["q_pred"][0].detach().cpu(), root_pred=ctx["root_pred"][0].detach().cpu())
        self._accumulate(f"{split}/loss", float(total) * B, B)
        for k, v in parts.items():
            if "/" not in k and k != "total":
                self._accumulate(f"{split}/{k}", float(v) * B, B)
        tgt, src = ctx["tgt"], ctx["src"]
        posed_copy = pose_sensors(tgt["sensors"], tgt["sensor_weights"], rotation_6d_to_matrix(batch["q_src"]),
                                  ctx["root_pred"], tgt["offsets"], CANONICAL_PARENTS)
        for suffix, posed in (("", ctx["posed_pred"]), ("_copy", posed_copy)):
            e, n = self.contact_error_batch(ctx["posed_src"], posed, src, tgt)
            self._accumulate(f"{split}/contact_error{suffix}", e, n)
        if batch["has_gt"].any():
            from .kinematics import forward_kinematics

            gt = batch["has_gt"]
            offs = tgt["offsets"][gt][:, None]
            _, p_gt = forward_kinematics(rotation_6d_to_matrix(batch["q_gt"][gt]), batch["root_gt"][gt], offs,
                                         CANONICAL_PARENTS)
            for suffix, q in (("", ctx["q_pred"]), ("_copy", batch["q_src"])):
                _, p_hat = forward_kinematics(rotation_6d_to_matrix(q[gt]), ctx["root_pred"][gt], offs, CANONICAL_PARENTS)
                h = tgt["height"][gt][:, None, None]
                mse = (((p_gt - p_hat) ** 2).sum(-1) / h).mean(dim=(1, 2))
                self._accumulate(f"{split}/mse{suffix}", float(mse.sum()), int(gt.sum()))

    def on_validation_epoch_end(self) -> None:
        overall: dict[str, list[float]] = {}
        for key, (total, count) in sorted(self._val_acc.items()):
            if count:
                self.log(f"val/{key}", total / count, sync_dist=True)
            metric = key.split("/", 1)[1]
            o = overall.setdefault(metric, [0.0, 0.0])
            o[0] += total
            o[1] += count
        for metric, (total, count) in overall.items():
            if count:
                self.log(f"val/{metric}", total / count, prog_bar=metric == "contact_error", sync_dist=True)
        self.log_clip()

    def log_clip(self) -> None:
        """One rendered clip (source beside retargeted target) per validation, to wandb when it is the logger."""
        clip = getattr(self, "_val_clip", None)
        logger = self.logger if self._trainer is not None else None
        if clip is None or logger is None or type(logger).__name__ != "WandbLogger":
            return
        dm = getattr(self.trainer, "datamodule", None)
        library = getattr(dm, "library", None)
        if library is None or self.bank is None:
            return
        import wandb

        from .render.video import clip_frames

        src = library.characters[self.bank.names[int(clip["src"])]]
        tgt = library.characters[self.bank.names[int(clip["tgt"])]]
        import tempfile
        from pathlib import Path

        import imageio.v3 as iio

        frames = clip_frames(src, clip["q_src"], clip["root_src"], tgt, clip["q_pred"], clip["root_pred"], max_frames=8,
                             height=160)
        # wandb.Video needs moviepy for raw arrays; a GIF file written with imageio does not
        with tempfile.TemporaryDirectory(prefix="meshret-clip-") as tmp:  # wandb copies the file as it logs it
            gif = Path(tmp) / f"val_{self.global_step}.gif"
            iio.imwrite(gif, frames, duration=125, loop=0)
            logger.experiment.log({"val/clip": wandb.Video(str(gif), format="gif"),
                                   "trainer/global_step": self.global_step})

    # -- checkpoints ----------------------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["meshret"] = {"format": CHECKPOINT_FORMAT, "version": __version__, "recipe": self.recipe}
