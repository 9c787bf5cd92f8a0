"""Build and run a training job from a plain recipe (what ``meshret fit`` calls)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch

from .atomic import atomic_torch_save, atomic_write_text
from .data.build import make_datamodule  # noqa: F401  (also the name benchmarks use)
from .errors import ConfigError


class AtomicCheckpointIO:
    """Lightning CheckpointIO that writes to a temporary file and renames it: a crash loses nothing."""

    def __new__(cls):
        from lightning.pytorch.plugins.io import TorchCheckpointIO

        class _Atomic(TorchCheckpointIO):
            def save_checkpoint(self, checkpoint, path, storage_options=None):
                path = Path(path)
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_torch_save(checkpoint, path)

        return _Atomic()


def import_plugins(modules) -> None:
    """Import the recipe's ``plugins: [module, ...]`` (unpackaged component modules), attributed to
    ``plugins: <module>`` (see :func:`meshret.plugins.import_module_plugins`)."""
    from .plugins import import_module_plugins

    import_module_plugins(modules)


def make_logger(recipe: dict, run_dir: Path, run_name: str):
    node = dict(recipe.get("logger") or {"type": "csv"})
    kind = node.get("type", "csv")
    if kind in ("none", None, False):
        return False
    if kind == "csv":
        from lightning.pytorch.loggers import CSVLogger

        return CSVLogger(save_dir=str(run_dir), name="logs", version="")
    if kind == "wandb":
        from lightning.pytorch.loggers import WandbLogger

        mode = os.environ.get("WANDB_MODE") or node.get("mode", "offline")
        os.environ["WANDB_MODE"] = mode
        logger = WandbLogger(project=node.get("project", "meshret"), name=node.get("name") or run_name,
                             group=node.get("group"), save_dir=str(run_dir), mode=mode, log_model=False,
                             config=recipe)
        return logger
    raise ConfigError(f"logger.type: unknown logger {kind!r}; expected csv, wandb or none")


def fit(recipe: dict, ckpt_path: str | None = None, run_name: str | None = None) -> dict:
    """Train; returns ``{"run_dir", "metrics"}``."""
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint
    from omegaconf import OmegaConf

    from .callbacks import ValidationClip
    from .task import MeshRetTask

    import_plugins(recipe.get("plugins"))
    if recipe.get("threads"):
        torch.set_num_threads(int(recipe["threads"]))
    L.seed_everything(int(recipe.get("seed", 0)), workers=True, verbose=False)
    name = recipe.get("name", "run")
    if ckpt_path:
        ckpt = Path(ckpt_path)
        if not ckpt.exists():
            raise ConfigError(f"ckpt_path: no such checkpoint {ckpt}")
        run_dir = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    else:
        run_name = run_name or f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
        run_dir = Path(recipe.get("run_dir", "runs")) / run_name
        i = 1
        while run_dir.exists():
            run_dir = run_dir.with_name(f"{run_name}-{i}")
            i += 1
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "recipe.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(recipe)))
    dm = make_datamodule(recipe)
    dm.setup("fit")
    task = MeshRetTask(recipe, bank=dm.bank)
    t = dict(recipe.get("trainer", {}))
    ck = dict(recipe.get("checkpoint", {}))
    # the best checkpoint by the validation contact error (kept beside last.ckpt)
    callbacks = [ModelCheckpoint(dirpath=str(run_dir / "checkpoints"), save_last=bool(ck.get("save_last", True)),
                                 every_n_train_steps=int(ck.get("every_n_train_steps", 0)) or None, save_top_k=-1
                                 if ck.get("every_n_train_steps") else 1, filename="{epoch}-{step}",
                                 monitor=ck.get("monitor", "val/contact_error"), mode=ck.get("mode", "min")),
                 ValidationClip()]
    logger = make_logger(recipe, run_dir, run_dir.name)
    try:
        trainer = L.Trainer(default_root_dir=str(run_dir), logger=logger, callbacks=callbacks,
                            plugins=[AtomicCheckpointIO()], num_sanity_val_steps=0, **t)
    except TypeError as exc:
        raise ConfigError(f"trainer: {exc}") from exc
    trainer.fit(task, datamodule=dm, ckpt_path=ckpt_path)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if getattr(v, "numel", lambda: 1)() == 1}
    atomic_write_text(run_dir / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True))
    if logger and hasattr(logger, "experiment") and recipe.get("logger", {}).get("type") == "wandb":
        import wandb

        wandb.finish()
    return {"run_dir": str(run_dir), "metrics": metrics}
