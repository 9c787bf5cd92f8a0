"""Retarget clips of any length and frame rate: ``Retargeter.from_checkpoint(path).retarget(motion, A, B)``.

Inference runs on 30 fps windows of the network's training length, overlapping by ``overlap`` frames;
overlapping outputs are cross-faded linearly (in 6D, then projected back onto rotations), so window
borders leave no seam. The result is resampled back to the clip's own frame rate. ``refine`` runs
test-time optimisation on the whole clip (:mod:`meshret.refine`). With no checkpoint
(:meth:`Retargeter.copy`), the starting point is Copy — the source's local rotations on the target —
which makes an optimisation-only retargeter.
"""

from __future__ import annotations

from pathlib import Path

import torch

from .bank import CharacterBank
from .errors import CheckpointError, MeshretError
from .motion import Motion
from .nets.retargeter import retarget_root
from .rotations import matrix_to_6d, rotation_6d_to_matrix


def load_checkpoint(path) -> dict:
    """Read a meshret checkpoint (plain containers); fail clearly on anything else."""
    from .task import CHECKPOINT_FORMAT

    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable meshret checkpoint ({type(exc).__name__}: {exc})") from exc
    meta = data.get("meshret") if isinstance(data, dict) else None
    if not meta or "recipe" not in meta:
        raise CheckpointError(f"{path}: not a meshret checkpoint (no 'meshret' entry with the recipe)")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {meta.get('format')} (meshret {meta.get('version')}); this "
                              f"meshret reads format {CHECKPOINT_FORMAT}. Retrain, or use the meshret version that wrote it.")
    return data


class Retargeter:
    """Retarget motions between characters.

    Args:
        task: a trained :class:`meshret.task.MeshRetTask`, or None for Copy (optimisation only).
        window: frames per network window at 30 fps (the training window by default).
        overlap: frames shared by consecutive windows (cross-faded).
    """

    def __init__(self, task=None, window: int | None = None, overlap: int | None = None, layout="paper",
                 field=None):
        self.task = task.eval() if task is not None else None
        recipe = task.recipe if task is not None else {}
        self.window = int(window or recipe.get("data", {}).get("window", 30))
        self.overlap = int(overlap if overlap is not None else max(1, self.window // 3))
        if self.overlap >= self.window:
            raise MeshretError(f"overlap ({self.overlap}) must be smaller than the window ({self.window})")
        self.layout = task.layout if task is not None else layout
        self._field = task.field if task is not None else field
        self._refine_field = None

    @classmethod
    def from_checkpoint(cls, path, **kwargs) -> "Retargeter":
        from .task import MeshRetTask

        data = load_checkpoint(path)
        task = MeshRetTask(data["meshret"]["recipe"])
        try:
            task.load_state_dict(data["state_dict"])
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: weights do not fit the recipe's network ({str(exc).splitlines()[0]})") from exc
        return cls(task, **kwargs)

    @classmethod
    def copy(cls, **kwargs) -> "Retargeter":
        return cls(None, **kwargs)

    @property
    def field(self):
        """The field refinement keeps: a clean-target DMI field (issue 8) matching the model's pairs."""
        if self._refine_field is None:
            from .fields.dmi import DMIField
            from .registry import SENSOR_LAYOUTS

            f = self._field
            layout = f.layout if f is not None and f.layout is not None else SENSOR_LAYOUTS.build(self.layout)
            L = getattr(f, "L", 20)
            ratio = getattr(f, "proximal_ratio", 0.5)
            groups = dict(f.groups) if f is not None else None
            self._refine_field = DMIField(L=L, proximal_ratio=ratio, groups=groups, clean=True, layout=layout)
        return self._refine_field

    # ------------------------------------------------------------------------------------------------
    def _windows(self, T: int) -> list[int]:
        if T <= self.window:
            return [0]
        stride = self.window - self.overlap
        starts = list(range(0, T - self.window + 1, stride))
        if starts[-1] != T - self.window:
            starts.append(T - self.window)
        return starts

    @torch.no_grad()
    def _network(self, q: torch.Tensor, root: torch.Tensor, bank: CharacterBank) -> torch.Tensor:
        """(T, 22, 6) network output for the whole clip by overlapping windows."""
        T = q.shape[0]
        W = min(self.window, T)
        src = {k: v for k, v in bank.select(torch.tensor([0])).items()}
        tgt = {k: v for k, v in bank.select(torch.tensor([1])).items()}
        acc = torch.zeros(T, 22, 6)
        wsum = torch.zeros(T, 1, 1)
        ramp = torch.ones(W)
        if self.overlap and T > W:
            r = torch.linspace(0, 1, self.overlap + 2)[1:-1]
            ramp[: self.overlap] = r
            ramp[-self.overlap:] = r.flip(0)
        starts = self._windows(T)
        for i, s in enumerate(starts):
            out, *_ = self.task.retarget(q[None, s:s + W], root[None, s:s + W], src, tgt)
            w = ramp.clone()
            if i == 0:
                w[: self.overlap] = 1.0
            if i == len(starts) - 1:
                w[-self.overlap:] = 1.0
            acc[s:s + W] += out["q"][0] * w[:, None, None]
            wsum[s:s + W] += w[:, None, None]
        return matrix_to_6d(rotation_6d_to_matrix(acc / wsum))

    def retarget(self, motion: Motion, source, target, refine: int = 0, refine_options: dict | None = None,
                 progress: bool = False) -> Motion:
        """The motion of ``source`` (a Character) retargeted onto ``target``, at the clip's own fps."""
        m30 = motion.resample(30.0)
        bank = CharacterBank.from_characters([source, target], self.layout)
        root = retarget_root(m30.root[None], bank.hip_height[:1], bank.hip_height[1:])[0]
        if self.task is not None:
            q = self._network(m30.rotations, m30.root, bank)
        else:
            q = m30.rotations.clone()
        if refine:
            from .refine import refine_motion

            q, root = refine_motion(m30, q, root, source, target, bank, self.field, steps=refine,
                                    progress=progress, **(refine_options or {}))
        out = Motion(root, q, 30.0, list(motion.joint_names), name=f"{motion.name}_on_{target.name}")
        return out.resample(motion.fps)


def write_motion(path, motion: Motion, character) -> Path:
    """Write a retargeted motion by extension: ``.bvh`` on the character's own skeleton, ``.glb`` animated."""
    from .errors import FileFormatError

    path = Path(path)
    if not path.parent.exists():
        raise FileFormatError(path, f"the output folder {path.parent} does not exist")
    ext = path.suffix.lower()
    if ext == ".bvh":
        from .io.bvh import write_bvh_motion
        from .io.rig import SourceRig
        from .joint_map import map_joints
        from .skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS

        rig, jmap = character.rig, character.joint_map
        if rig is None:  # a generated character: write the canonical skeleton
            import numpy as np

            rest = np.tile(np.eye(4), (22, 1, 1))
            rest[:, :3, 3] = character.rest_joints.double().numpy()
            rig = SourceRig(list(CANONICAL_JOINTS), list(CANONICAL_PARENTS), rest, {"format": "canonical"})
            jmap = map_joints(rig.names, rig.parents)
        write_bvh_motion(path, motion, character.skeleton.offsets, rig, jmap)
        return path
    if ext == ".glb":
        from .io.gltf_write import write_gltf_animation

        return write_gltf_animation(path, character, motion)
    raise FileFormatError(path, f"unsupported output extension {ext!r}; use .bvh or .glb")
