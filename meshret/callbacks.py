"""Lightning callbacks of a training run (what :func:`meshret.training.fit` adds to the trainer).

:class:`ValidationClip` renders one validation clip (the source beside the retargeted target) at the
end of every validation and hands it to the logger's ``log_video`` (wandb). The task knows nothing of
rendering or of wandb: it returns its outputs from ``validation_step`` and the callback keeps the
first item of the first batch.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import lightning as L


class ValidationClip(L.Callback):
    """Log one rendered validation clip per validation to a logger that has ``log_video``.

    Runs on rank 0 only; the GIF is written to a temporary folder that is removed once the logger
    has taken it (wandb copies the file into its run folder when it is logged).

    Args:
        key: the logged key.
        max_frames: frames rendered (evenly over the window).
        height: pixel height of the clip.
    """

    def __init__(self, key: str = "val/clip", max_frames: int = 8, height: int = 160):
        self.key = key
        self.max_frames = int(max_frames)
        self.height = int(height)
        self._clip: dict | None = None

    @staticmethod
    def _logger(trainer):
        logger = trainer.logger
        return logger if logger is not None and hasattr(logger, "log_video") else None

    def on_validation_epoch_start(self, trainer, pl_module) -> None:
        self._clip = None

    def on_validation_batch_end(self, trainer, pl_module, outputs, batch, batch_idx, dataloader_idx=0) -> None:
        if self._clip is not None or not trainer.is_global_zero or self._logger(trainer) is None:
            return
        if not isinstance(outputs, dict) or "q_pred" not in outputs:
            return
        self._clip = {k: batch[k][0].detach().cpu() for k in ("src", "tgt", "q_src", "root_src")}
        self._clip.update(q_pred=outputs["q_pred"][0].detach().cpu(), root_pred=outputs["root_pred"][0].detach().cpu())

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        clip, self._clip = self._clip, None
        logger = self._logger(trainer)
        if clip is None or logger is None or not trainer.is_global_zero:
            return
        library = getattr(trainer.datamodule, "library", None)
        bank = getattr(pl_module, "bank", None)
        if library is None or bank is None:
            return
        import imageio.v3 as iio

        from .render.video import clip_frames

        src = library.characters[bank.names[int(clip["src"])]]
        tgt = library.characters[bank.names[int(clip["tgt"])]]
        frames = clip_frames(src, clip["q_src"], clip["root_src"], tgt, clip["q_pred"], clip["root_pred"],
                             max_frames=self.max_frames, height=self.height)
        folder = Path(tempfile.mkdtemp(prefix="meshret-clip-"))
        try:
            # a GIF file: wandb.Video needs moviepy for raw arrays, not for a file written by imageio
            gif = folder / f"val_{trainer.global_step}.gif"
            iio.imwrite(gif, frames, duration=125, loop=0)
            logger.log_video(self.key, [str(gif)], step=trainer.global_step, format=["gif"])
        finally:
            shutil.rmtree(folder, ignore_errors=True)
