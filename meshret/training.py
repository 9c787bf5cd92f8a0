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


def trained_batches(trainer) -> int:
    """Training batches done so far (Lightning's ``global_step`` counts the optimiser steps: two per batch)."""
    return int(trainer.fit_loop.epoch_loop.batch_progress.total.processed)


def make_checkpoint_callback(dirpath: Path, every_n_batches: int, save_last: bool):
    """A ModelCheckpoint that saves every ``every_n_batches`` training batches (and at each epoch end), with
    files named ``epoch=E-batch=N.ckpt`` by the training batches done, plus ``last.ckpt``."""
    from lightning.pytorch.callbacks import ModelCheckpoint

    class BatchCheckpoint(ModelCheckpoint):
        def _monitor_candidates(self, trainer):
            out = super()._monitor_candidates(trainer)
            out["batch"] = torch.tensor(trained_batches(trainer))
            return out

        def _save_checkpoint(self, trainer, filepath):
            if trainer.logger is not None:  # the log rows up to this checkpoint are on disk with it
                trainer.logger.save()
            super()._save_checkpoint(trainer, filepath)

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            n = trained_batches(trainer)
            if every_n_batches < 1 or n % every_n_batches or self._should_skip_saving_checkpoint(trainer):
                return
            candidates = self._monitor_candidates(trainer)
            self._save_topk_checkpoint(trainer, candidates)
            self._save_last_checkpoint(trainer, candidates)

    return BatchCheckpoint(dirpath=str(dirpath), save_last=save_last, save_top_k=-1 if every_n_batches else 1,
                           filename="{epoch}-{batch}")


def _samplers(loader) -> list:
    """The samplers of a DataLoader that Lightning would call ``set_epoch`` on (``sampler`` and
    ``batch_sampler.sampler``), each once."""
    found = {}
    for s in (getattr(loader, "sampler", None), getattr(getattr(loader, "batch_sampler", None), "sampler", None)):
        if s is not None and callable(getattr(s, "set_epoch", None)):
            found[id(s)] = s
    return list(found.values())


class ResumableLoader:
    """A training DataLoader that resumes mid-epoch in the same data order (Lightning's ``state_dict`` /
    ``load_state_dict`` loader interface).

    The state is the number of batches the epoch has *trained* (set by :func:`make_resume_callback`, not
    the batches drawn: Lightning draws one ahead) and the sampler's epoch. On resume the sampler is put
    back in that epoch and the first ``n`` batches of the epoch are drawn and dropped, so the run goes on
    with batch ``n + 1`` of the same order; every other attribute (sampler, batch size, dataset) is the
    wrapped loader's.

    The epoch has to travel in the state: Lightning loads it and draws the resumed epoch's first batch
    (its one-batch prefetch) *before* it calls ``set_epoch``, so an epoch-dependent sampler such as
    :class:`~meshret.data.datamodule.EpochWindowSampler` would otherwise hand out epoch 0's order.
    """

    def __init__(self, loader):
        self.loader = loader
        self.trained = 0
        self._skip = 0

    def __len__(self) -> int:
        return len(self.loader)

    def __iter__(self):
        skip, self._skip = self._skip, 0
        it = iter(self.loader)
        for _ in range(skip):
            next(it, None)
        return it

    def __getattr__(self, name):
        if name == "loader":
            raise AttributeError(name)
        return getattr(self.loader, name)

    def state_dict(self) -> dict:
        epochs = [int(s.epoch) for s in _samplers(self.loader) if isinstance(getattr(s, "epoch", None), int)]
        out = {"trained_in_epoch": int(self.trained)}
        if epochs:
            out["sampler_epoch"] = epochs[0]
        return out

    def load_state_dict(self, state: dict) -> None:
        n = int(state.get("trained_in_epoch", 0))
        self._skip = n if 0 < n < len(self.loader) else 0
        self.trained = self._skip
        if self._skip and "sampler_epoch" in state:  # mid-epoch: the order of the epoch that was running
            for s in _samplers(self.loader):
                s.set_epoch(int(state["sampler_epoch"]))


def make_resume_callback():
    """A callback that keeps every :class:`ResumableLoader`'s trained-batch count (run before checkpoints)."""
    from lightning.pytorch.callbacks import Callback

    class _TrackBatches(Callback):
        @staticmethod
        def _loaders(trainer):
            cl = trainer.fit_loop._combined_loader
            return [dl for dl in (cl.flattened if cl is not None else []) if isinstance(dl, ResumableLoader)]

        def on_train_epoch_start(self, trainer, pl_module):  # a fresh epoch (Lightning skips it on a mid-epoch resume)
            for dl in self._loaders(trainer):
                dl.trained = 0

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            for dl in self._loaders(trainer):
                dl.trained += 1

    return _TrackBatches()


def make_line_progress_callback(every: float | None = None, file=None):
    """Training progress off a terminal: a plain line at most every ``every`` seconds (default
    :data:`meshret.progress.LINE_EVERY_S`) and one per finished epoch, instead of Lightning's bar (whose
    carriage returns make one unreadable line per epoch in a log file or CI):
    ``meshret fit: epoch 2/8, batch 17/40 (batches trained 57), loss 0.8123, 41 s elapsed``."""
    import sys

    from lightning.pytorch.callbacks import Callback

    from .progress import LINE_EVERY_S

    class _LineProgress(Callback):
        def __init__(self):
            self.every = LINE_EVERY_S if every is None else float(every)
            self.t0 = self.last = None

        def _print(self, trainer, batch: int | None) -> None:
            loss = trainer.callback_metrics.get("train/loss")
            epochs = f"/{trainer.max_epochs}" if trainer.max_epochs and trainer.max_epochs > 0 else ""
            at = f", batch {batch}/{trainer.num_training_batches}" if batch is not None else " done"
            print(f"meshret fit: epoch {trainer.current_epoch + 1}{epochs}{at} (batches trained "
                  f"{trained_batches(trainer)})" + (f", loss {float(loss):.4f}" if loss is not None else "")
                  + f", {time.monotonic() - self.t0:.0f} s elapsed", file=file or sys.stderr, flush=True)

        def on_train_start(self, trainer, pl_module):
            self.t0 = self.last = time.monotonic()

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            now = time.monotonic()
            if now - self.last >= self.every:
                self.last = now
                self._print(trainer, batch_idx + 1)

        def on_train_epoch_end(self, trainer, pl_module):
            self.last = time.monotonic()
            self._print(trainer, None)

    return _LineProgress()


def read_resume_checkpoint(ckpt: Path, task) -> dict:
    """The checkpoint to resume, after checking that its weights fit ``task``'s network (ConfigError if not)."""
    if not ckpt.is_file():
        raise ConfigError(f"ckpt_path: no such checkpoint {ckpt}")
    try:
        data = torch.load(ckpt, map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - whatever the unpickler says, the file is not a checkpoint
        raise ConfigError(f"ckpt_path: {ckpt} is not a readable checkpoint ({type(exc).__name__})") from None
    state = data.get("state_dict") if isinstance(data, dict) else None
    if not isinstance(state, dict) or "loops" not in data:
        raise ConfigError(f"ckpt_path: {ckpt} is not a meshret fit checkpoint (no training state to resume)")
    own = task.state_dict()
    missing = sorted(set(own) - set(state))
    extra = sorted(set(state) - set(own))
    wrong = [k for k in own if k in state and tuple(own[k].shape) != tuple(state[k].shape)]
    if missing or extra or wrong:
        if wrong:
            k = wrong[0]
            why = f"{k} is {tuple(state[k].shape)} in the checkpoint, {tuple(own[k].shape)} in the recipe's network"
        else:
            why = f"{len(missing)} weights missing, {len(extra)} unexpected (e.g. {(missing or extra)[0]})"
        raise ConfigError(f"ckpt_path: {ckpt} does not fit the recipe ({why}); resume with the recipe and "
                          f"overrides the run was trained with (its recipe.yaml)")
    return data


def _keep_csv_rows(logger, rows: list[dict]) -> None:
    """Put the rows logged before the resumed checkpoint back into a fresh CSVLogger's metrics.csv."""
    import csv

    writer = logger.experiment  # creating it removes the old file
    if not rows:
        return
    keys = sorted(set().union(*rows))
    with open(writer.metrics_file_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    writer.metrics_keys = keys


def _csv_rows_before(path: Path, step: int) -> list[dict]:
    """The rows of a metrics.csv logged before batch ``step`` (its ``step`` column counts batches, from 0;
    later rows were logged after the checkpoint and are redone by the resumed run)."""
    import csv

    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for r in rows:
        try:
            if int(float(r.get("step") or 0)) < step:
                out.append({k: v for k, v in r.items() if v not in (None, "")})
        except ValueError:
            continue
    return out


def load_initial_weights(task, source) -> None:
    """Start a new run from earlier weights: recipe key ``init_weights``, ``pretrained`` (the bundled
    model) or a path to a ``meshret fit`` checkpoint or exported weights. They must fit the recipe's
    network exactly (a :class:`~meshret.errors.ConfigError` naming the key otherwise)."""
    from .retarget import PRETRAINED_WEIGHTS, load_checkpoint

    path = PRETRAINED_WEIGHTS if str(source) == "pretrained" else Path(str(source))
    if not path.is_file():
        raise ConfigError(f"init_weights: no such file {path}")
    try:
        state = load_checkpoint(path)["state_dict"]
        initial = getattr(task.net, "initial_state", None)
        if callable(initial):  # e.g. a two-pass network started from one pass's weights twice
            state = initial(state)
        task.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError) as exc:
        raise ConfigError(f"init_weights: {path} does not fit the recipe's network "
                          f"({str(exc).splitlines()[0][:200]})") from None
    hook = getattr(task.net, "after_initial_weights", None)
    if callable(hook):  # e.g. a network that starts from earlier features with a fresh head
        hook()


def fit(recipe: dict, ckpt_path: str | None = None, run_name: str | None = None) -> dict:
    """Train; returns ``{"run_dir", "checkpoint", "metrics"}`` (absolute paths).

    A resume (``ckpt_path``) is checked against the recipe's network before the run folder is touched; it
    keeps the earlier rows of ``logs/metrics.csv``. Checkpoints go every ``checkpoint.every_n_train_steps``
    training *batches* (one batch = one generator and one discriminator step), named ``epoch=E-batch=N``.
    """
    import lightning as L
    from omegaconf import OmegaConf

    from .callbacks import ValidationClip
    from .task import MeshRetTask

    import_plugins(recipe.get("plugins"))
    if recipe.get("threads"):
        torch.set_num_threads(int(recipe["threads"]))
    L.seed_everything(int(recipe.get("seed", 0)), workers=True, verbose=False)
    name = recipe.get("name", "run")
    ckpt = Path(ckpt_path).resolve() if ckpt_path else None
    if ckpt is not None and not ckpt.is_file():
        raise ConfigError(f"ckpt_path: no such checkpoint {ckpt}")
    dm = make_datamodule(recipe)
    dm.setup("fit")
    _plain_train_loader = dm.train_dataloader
    dm.train_dataloader = lambda: ResumableLoader(_plain_train_loader())  # resumes mid-epoch in order
    task = MeshRetTask(recipe, bank=dm.bank)
    resumed = read_resume_checkpoint(ckpt, task) if ckpt is not None else None
    if ckpt is None and recipe.get("init_weights"):
        load_initial_weights(task, recipe["init_weights"])
    if ckpt is not None:  # nothing in the run folder changes before this point
        run_dir = ckpt.parent.parent if ckpt.parent.name == "checkpoints" else ckpt.parent
    else:
        run_name = run_name or f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
        run_dir = Path(recipe.get("run_dir", "runs")).resolve() / run_name
        i = 1
        while run_dir.exists():
            run_dir = run_dir.with_name(f"{run_name}-{i}")
            i += 1
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "recipe.yaml", OmegaConf.to_yaml(OmegaConf.create(recipe)))
    t = dict(recipe.get("trainer", {}))
    import sys

    lines = []  # off a terminal, plain progress lines replace Lightning's bar (see make_line_progress_callback)
    if t.get("enable_progress_bar", True) and not sys.stderr.isatty():
        t["enable_progress_bar"] = False
        lines = [make_line_progress_callback()]
    # the datamodule's EpochWindowSampler shards the windows itself (and validation runs whole on
    # every rank); Lightning's sampler wrapper would shard them a second time
    t.setdefault("use_distributed_sampler", False)
    if t.get("strategy") == "ddp":  # the generator's loss never reaches the discriminator's weights (and the
        t["strategy"] = "ddp_find_unused_parameters_true"  # reverse): DDP must be told, or it stops at step 1
    ck = dict(recipe.get("checkpoint", {}))
    every = int(ck.get("every_n_batches", ck.get("every_n_train_steps", 0)) or 0)
    # every ``every`` batches, and the best by the validation contact error (kept beside last.ckpt)
    checkpoints = make_checkpoint_callback(run_dir / "checkpoints", every, bool(ck.get("save_last", True)))
    # the best by the validation contact error, kept beside them (a monitored checkpoint cannot also
    # save every N batches: before the first validation its monitor does not exist)
    from lightning.pytorch.callbacks import ModelCheckpoint

    best = ModelCheckpoint(dirpath=str(run_dir / "checkpoints"), monitor=ck.get("monitor", "val/contact_error"),
                           mode=ck.get("mode", "min"), save_top_k=1, filename="best-{epoch}")
    logger = make_logger(recipe, run_dir, run_dir.name)
    if resumed is not None and logger and type(logger).__name__ == "CSVLogger":
        progress = resumed.get("loops", {}).get("fit_loop", {}).get("epoch_loop.batch_progress", {})
        done = int(progress.get("total", {}).get("processed", int(resumed.get("global_step", 0)) // 2))
        _keep_csv_rows(logger, _csv_rows_before(run_dir / "logs" / "metrics.csv", done))
    del resumed
    try:
        trainer = L.Trainer(default_root_dir=str(run_dir), logger=logger,
                            callbacks=[make_resume_callback(), checkpoints, best, ValidationClip(), *lines],
                            plugins=[AtomicCheckpointIO()], num_sanity_val_steps=0, **t)
    except TypeError as exc:
        raise ConfigError(f"trainer: {exc}") from exc
    trainer.fit(task, datamodule=dm, ckpt_path=str(ckpt) if ckpt else None)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if getattr(v, "numel", lambda: 1)() == 1}
    atomic_write_text(run_dir / "metrics.json", json.dumps(metrics, indent=1, sort_keys=True))
    if logger and hasattr(logger, "experiment") and recipe.get("logger", {}).get("type") == "wandb":
        import wandb

        wandb.finish()
    last = run_dir / "checkpoints" / "last.ckpt"
    checkpoint = last if last.exists() else Path(best.best_model_path) if best.best_model_path else None
    return {"run_dir": str(run_dir), "checkpoint": str(checkpoint.resolve()) if checkpoint else None,
            "batches": trained_batches(trainer), "metrics": metrics}
