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


#: Weights of the bundled model (``meshret fit recipe=pretrained``, weights and recipe only).
PRETRAINED_WEIGHTS = Path(__file__).resolve().parent / "weights" / "pretrained.pt"


def load_checkpoint(path) -> dict:
    """Read a meshret checkpoint (plain containers); fail clearly on anything else."""
    from .inference import CHECKPOINT_FORMAT

    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise CheckpointError(f"{path}: not a readable meshret checkpoint ({type(exc).__name__}: "
                              f"{str(exc).split('.')[0][:80]})") from exc
    meta = data.get("meshret") if isinstance(data, dict) else None
    if not meta or "recipe" not in meta:
        raise CheckpointError(f"{path}: not a meshret checkpoint (no 'meshret' entry with the recipe)")
    if meta.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{path}: checkpoint format {meta.get('format')} (meshret {meta.get('version')}); this "
                              f"meshret reads format {CHECKPOINT_FORMAT}. Retrain, or use the meshret version that wrote it.")
    return data


def export_weights(ckpt, out) -> Path:
    """Strip a ``meshret fit`` checkpoint to what inference reads: the recipe and the weights.

    Optimiser states, loop counters and callbacks' states are dropped (the bundled model is made this
    way from its run's ``last.ckpt``); the result loads with ``torch.load(weights_only=True)``.
    """
    from .atomic import atomic_torch_save

    data = load_checkpoint(ckpt)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_torch_save({"meshret": data["meshret"], "state_dict": data["state_dict"]}, out)
    return out


class Retargeter:
    """Retarget motions between characters.

    Args:
        task: a trained network with a task's inference interface (a :class:`meshret.inference.RetargetNetwork`
            or a :class:`meshret.task.MeshRetTask`), or None for Copy (optimisation only).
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
        """The network of a ``meshret fit`` checkpoint (or exported weights), as a
        :class:`~meshret.inference.RetargetNetwork`: inference imports no Lightning."""
        from .inference import RetargetNetwork

        data = load_checkpoint(path)
        task = RetargetNetwork(data["meshret"]["recipe"])
        try:
            task.load_task_weights(data["state_dict"])
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: weights do not fit the recipe's network ({str(exc).splitlines()[0]})") from exc
        return cls(task, **kwargs)

    @classmethod
    def pretrained(cls, **kwargs) -> "Retargeter":
        """The network bundled with the package (recipe ``pretrained``, see :data:`PRETRAINED_WEIGHTS`)."""
        if not PRETRAINED_WEIGHTS.exists():
            raise CheckpointError(f"{PRETRAINED_WEIGHTS}: this install has no bundled weights; pass --ckpt CKPT "
                                  f"(a meshret fit checkpoint) or --ckpt none")
        return cls.from_checkpoint(PRETRAINED_WEIGHTS, **kwargs)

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

    batched = True
    """Run the network on all windows at once, the clip's source features computed once (``_network``);
    False: one window at a time through :meth:`MeshRetTask.retarget` (the reference path)."""
    window_batch = 64
    """Windows per forward pass of the transformer on the batched path."""
    segment = 150
    """Frames per piece when the batched path computes the source field of a whole clip (memory only)."""
    feature_stride: int | None = None
    """Frames: a network with per-frame latents (the light network) has them computed on every n-th frame
    and interpolated linearly between (the temporal head still runs on every frame); None: the network's
    own ``feature_stride`` (its recipe's ``model.feature_stride``, default 1: every frame). The windowed
    reference path (``batched = False``) and training read every frame."""

    @torch.no_grad()
    def _network(self, q: torch.Tensor, root: torch.Tensor, bank: CharacterBank,
                 batched: bool | None = None, q_base: torch.Tensor | None = None, net=None) -> torch.Tensor:
        """(T, 22, 6) network output for the whole clip by overlapping windows, cross-faded.

        Args:
            q: (T, 22, 6) source local rotations at 30 fps; root: (T, 3) cm.
            bank: the source (index 0) and the target (index 1).
            batched: default :attr:`batched`. True: every window goes through one batched forward pass
                (:meth:`_window_outputs`); False: the windows one by one through ``task.retarget``.
                Both give the same windows (tested), so the cross-faded result is the same.
            q_base: (T, 22, 6) the placed pose a network after the arm placement corrects
                (:mod:`meshret.nets.after_stage`), or None: Copy.
            net: the network run, default ``task.net`` (a two-pass network's first pass,
                :mod:`meshret.nets.two_pass`, is run through here too; it must be frame-local on the
                batched path).
        """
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
        if self.batched if batched is None else batched:
            outs = self._window_outputs(q, root, src, tgt, starts, W, q_base, net)
        elif net is not None and net is not self.task.net:
            from .inference import forward_pass

            task = self.task
            outs = [forward_pass(task.field, net, task.coords, task.parts, q[None, s:s + W], root[None, s:s + W],
                                 src, tgt, False, None if q_base is None else q_base[None, s:s + W])[0]["q"][0]
                    for s in starts]
        else:
            # an output placement stage (meshret.nets.placed) runs once over the clip, in retarget()
            outs = [self.task.retarget(q[None, s:s + W], root[None, s:s + W], src, tgt, place=False,
                                       q_base=None if q_base is None else q_base[None, s:s + W])[0]["q"][0]
                    for s in starts]
        for i, s in enumerate(starts):
            w = ramp.clone()
            if i == 0:
                w[: self.overlap] = 1.0
            if i == len(starts) - 1:
                w[-self.overlap:] = 1.0
            acc[s:s + W] += outs[i] * w[:, None, None]
            wsum[s:s + W] += w[:, None, None]
        return matrix_to_6d(rotation_6d_to_matrix(acc / wsum))

    def _window_outputs(self, q, root, src: dict, tgt: dict, starts: list[int], W: int,
                        q_base: torch.Tensor | None = None, net=None) -> torch.Tensor:
        """(n_windows, W, 22, 6) network outputs of the windows ``q[s:s + W]``, batched.

        With the paper's wiring (:class:`~meshret.nets.retargeter.MeshRetNet` and a DMI encoder whose
        frames are independent, ``frame_local``), nothing is computed twice: the source's sensor FK,
        pair field and DMI features once for the clip (frames are independent in all three), the
        geometry latents once per character, and only the motion encoder (its root velocity restarts
        at each window's first frame) and the transformer per window. Any other network gets the
        windows stacked into batches of :attr:`window_batch` through ``task.retarget``. A network with
        ``frame_local`` per-frame latents (``frame_features``) and a ``temporal_head`` (the light network)
        gets its latents once for the clip and the head per window.
        """
        from .nets.retargeter import MeshRetNet

        task, net = self.task, self.task.net if net is None else net
        idx = torch.tensor(starts)[:, None] + torch.arange(W)  # (n, W) frame of each window slot
        qw, rw = q[idx], root[idx]
        n, step = len(starts), max(1, int(self.window_batch))
        one = lambda d, k: {key: v.expand(k, *v.shape[1:]) for key, v in d.items()}  # noqa: E731
        if callable(getattr(net, "frame_features", None)) and getattr(net, "frame_local", False):
            # a network whose steps up to a temporal head read one frame each (the light network):
            # the clip's per-frame latents once (source and Copy sensors, fields, pair encoder), then
            # only the temporal head per window
            h = self._clip_frame_features(q, root, src, tgt, q_base, net)  # (T, d)
            bw = q_base[idx] if q_base is not None else None
            # a network that solves the arms on the target's bones (meshret.nets.light_ik) reads their offsets
            bones = (lambda k: {"offsets_tgt": tgt["offsets"].expand(k, -1, -1)}) \
                if getattr(net, "reads_target_offsets", False) else (lambda k: {})
            return torch.cat([net.temporal_head(h[idx[i:i + step]], qw[i:i + step], rw[i:i + step],
                                                src["hip_height"].expand(len(qw[i:i + step])),
                                                tgt["hip_height"].expand(len(qw[i:i + step])),
                                                None if bw is None else bw[i:i + step],
                                                **bones(len(qw[i:i + step])))["q"]
                              for i in range(0, n, step)])
        if q_base is not None or net is not task.net:
            from .errors import ConfigError

            raise ConfigError("a base pose (or a first pass) is read only by a network with frame_features "
                              "(the light network)")
        if type(net).forward is not MeshRetNet.forward or not getattr(getattr(net, "dmi", None), "frame_local", False):
            return torch.cat([task.retarget(qw[i:i + step], rw[i:i + step], one(src, len(qw[i:i + step])),
                                            one(tgt, len(qw[i:i + step])), place=False)[0]["q"]
                              for i in range(0, n, step)])
        h_field = self._clip_field_features(q, root, src, tgt)  # (T, d)
        h_geo_src = net.geometry(src["sensors"], src["sensor_valid"], task.coords, task.parts, src["height"])
        h_geo_tgt = net.geometry(tgt["sensors"], tgt["sensor_valid"], task.coords, task.parts, tgt["height"])
        outs = []
        for i in range(0, n, step):
            qi, ri, k = qw[i:i + step], rw[i:i + step], len(qw[i:i + step])
            h_motion = net.motion(qi, ri, src["height"].expand(k))
            outs.append(net.transformer(h_field[idx[i:i + step]], h_geo_tgt.expand(k, -1), h_motion,
                                        h_geo_src.expand(k, -1), qi))
        return torch.cat(outs)

    def _clip_frame_features(self, q, root, src: dict, tgt: dict, q_base=None, net=None) -> torch.Tensor:
        """(T, d) ``net.frame_features`` of the whole clip, in pieces of :attr:`segment` frames (side by side
        on threads, :mod:`meshret.frame_threads`), on every :attr:`feature_stride`-th frame and interpolated
        between, from the inputs :func:`meshret.inference.source_inputs` computes (the Copy pose's field
        among them; on ``q_base`` (T, 22, 6) where given); ``net`` default ``task.net``."""
        from .frame_threads import map_frame_ranges
        from .inference import source_inputs
        from .nets.arm_placement import every_nth_frame, interpolate_frames

        task, net = self.task, self.task.net if net is None else net
        T = q.shape[0]
        stride = self.feature_stride if self.feature_stride is not None else getattr(net, "feature_stride", 1)
        idx = every_nth_frame(T, stride)  # frame-local latents: any subset of frames is computed alike
        q, root = q[idx], root[idx]
        q_base = q_base[idx] if q_base is not None else None

        def piece(a: int, b: int) -> torch.Tensor:
            qs, rs = q[None, a:b], root[None, a:b]
            p, extra = source_inputs(task.field, net, task.coords, task.parts, qs, rs, src, tgt,
                                     None if q_base is None else q_base[None, a:b])
            return net.frame_features(qs, p["field_src"], task.coords, src["height"], tgt["height"], **extra)[0]

        h = torch.cat(map_frame_ranges(piece, q.shape[0], most=max(1, int(self.segment))))
        return h if len(idx) == T else interpolate_frames(h[None], idx, T)[0]

    def _clip_field_features(self, q, root, src: dict, tgt: dict) -> torch.Tensor:
        """(T, d) DMI features of the whole clip (what ``task.retarget`` feeds the DMI encoder, per frame),
        in pieces of :attr:`segment` frames."""
        from .sensors import pose_sensors
        from .skeleton import CANONICAL_PARENTS

        task = self.task
        field = task.field
        parts = []
        for a in range(0, q.shape[0], max(1, int(self.segment))):
            qs, rs = q[None, a:a + self.segment], root[None, a:a + self.segment]
            posed = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(qs), rs,
                                 src["offsets"], CANONICAL_PARENTS)
            selection = field.select(posed, src["sensor_valid"], task.parts)
            f = field.compute(posed, selection, src["sensor_valid"], tgt["sensor_valid"], task.coords,
                              height=src["height"])
            if hasattr(field, "clean_source"):
                f = field.clean_source(f, posed, src["arm_radius"])
            parts.append(task.net.dmi(f, src["height"])[0])
        return torch.cat(parts)

    def retarget(self, motion: Motion, source, target, refine: int = 0, refine_options: dict | None = None,
                 progress: bool = True, place_arms: bool | dict | None = None) -> Motion:
        """The motion of ``source`` (a Character) retargeted onto ``target``, at the clip's own fps.

        ``progress``: refinement reports its steps (a bar on a terminal, a line every few seconds off one).
        ``place_arms``: True (or a dict of :class:`~meshret.nets.arm_placement.PlacementOptions`) puts the
        network's (or Copy's) arms on the source's hand contacts and out of the body
        (:mod:`meshret.nets.arm_placement`) before any refinement; None (default) runs the network's own
        output stage where it has one (its ``placement_options()``, e.g. the bundled network's), False none.
        A network that runs after the placement (:mod:`meshret.nets.after_stage`) gets it on Copy first:
        None or True its own ``input_placement``, a dict those options, False none (it then corrects Copy).
        """
        if refine < 0:
            from .errors import InvalidValueError

            raise InvalidValueError(f"refine: expected a number of steps >= 0, got {refine}")
        m30 = motion.resample(30.0)
        if self.task is None and not refine and not place_arms:  # Copy: no sensors needed (no ray casting)
            from .bank import hip_heights

            bank, hips = None, hip_heights(torch.stack([source.rest_joints, target.rest_joints]))
        else:
            bank = CharacterBank.from_characters([source, target], self.layout)
            hips = bank.hip_height
        root = retarget_root(m30.root[None], hips[:1], hips[1:])[0]
        input_stage = getattr(self.task.net, "input_placement_options", None) if self.task is not None else None
        if callable(input_stage):  # the placement on Copy, then the network on the placed pose
            q_base = None
            if place_arms is not False:
                opts = input_stage() if place_arms in (None, True) else dict(place_arms)
                q_base = self._place_arms(m30, m30.rotations.clone(), root, bank, source, target, opts)
            q = self._network(m30.rotations, m30.root, bank, q_base=q_base)
            guard = getattr(self.task.net, "output_guard_options", lambda: None)()
            if guard and q_base is not None:  # the residual undone near contacts and where it sinks an arm
                q = self._guard_to_base(m30, q, q_base, root, bank, target, guard)
            place_arms = False
        elif callable(getattr(self.task.net, "first_pass", None) if self.task is not None else None):
            # two passes (meshret.nets.two_pass): the second corrects the first's output
            q_first = self._network(m30.rotations, m30.root, bank, net=self.task.net.first_pass())
            q = self._network(m30.rotations, m30.root, bank, q_base=q_first)
        elif self.task is not None:
            q = self._network(m30.rotations, m30.root, bank)
        else:
            q = m30.rotations.clone()
        if place_arms is None:
            own = getattr(self.task.net, "placement_options", None) if self.task is not None else None
            place_arms = (own() if callable(own) else None) or False  # the network's own output stage, over the clip
        if place_arms:
            q = self._place_arms(m30, q, root, bank, source, target, {} if place_arms is True else dict(place_arms))
        if refine:
            from .refine import refine_motion

            q, root = refine_motion(m30, q, root, source, target, bank, self.field, steps=refine,
                                    progress=progress, **(refine_options or {}))
        out = Motion(root, q, 30.0, list(motion.joint_names), name=f"{motion.name}_on_{target.name}")
        return out.resample(motion.fps, num_frames=motion.num_frames)  # the input's frame count, exactly


    @torch.no_grad()
    def _place_arms(self, m30: Motion, q, root, bank: CharacterBank, source, target, options: dict) -> torch.Tensor:
        """(T, 22, 6) ``q`` with the arms placed (:func:`meshret.nets.arm_placement.place_arms`)."""
        from .body_sdf import body_sdf
        from .errors import ConfigError
        from .nets.arm_placement import PlacementOptions, every_nth_frame, place_arms
        from .registry import SENSOR_LAYOUTS
        from .sensors import pose_sensors
        from .sensors.samples import stack_samples
        from .skeleton import CANONICAL_PARENTS

        try:
            opts = PlacementOptions(**options)
        except TypeError as exc:
            raise ConfigError(f"place_arms: {exc}") from exc
        layout = self.layout if not isinstance(self.layout, str) else SENSOR_LAYOUTS.build(self.layout)
        src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
        idx = every_nth_frame(m30.num_frames, opts.stride)  # the only frames the stage reads of the source
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(m30.rotations[idx][None]),
                                 m30.root[idx][None], src["offsets"], CANONICAL_PARENTS)
        if not opts.push:  # the contact transfer alone reads the sensors only (no samples, no distance grid)
            return place_arms(q[None], root[None], src, tgt, posed_src, layout, None, opts,
                              q_copy=m30.rotations[None])[0]
        smp = stack_samples([target], n_arm=int(opts.arm_samples), n_body=896, seed=0, arm_by=opts.arm_sampling)
        return place_arms(q[None], root[None], src, tgt, posed_src, layout, (smp.rows, smp.weights, smp.n_arm),
                          opts, sdf=body_sdf(target), q_copy=m30.rotations[None])[0]


    @torch.no_grad()
    def _guard_to_base(self, m30: Motion, q, q_base, root, bank: CharacterBank, target, options: dict) -> torch.Tensor:
        """(T, 22, 6) ``q`` through :func:`meshret.nets.after_stage.guard_to_base` towards ``q_base``."""
        from .body_sdf import body_sdf
        from .nets.after_stage import BaseGuardOptions, guard_to_base
        from .nets.arm_placement import every_nth_frame
        from .registry import SENSOR_LAYOUTS
        from .sensors import pose_sensors
        from .sensors.samples import stack_samples
        from .skeleton import CANONICAL_PARENTS

        opts = BaseGuardOptions(**options)
        layout = self.layout if not isinstance(self.layout, str) else SENSOR_LAYOUTS.build(self.layout)
        src, tgt = bank.select(torch.tensor([0])), bank.select(torch.tensor([1]))
        idx = every_nth_frame(m30.num_frames, opts.stride)
        posed_src = pose_sensors(src["sensors"], src["sensor_weights"], rotation_6d_to_matrix(m30.rotations[idx][None]),
                                 m30.root[idx][None], src["offsets"], CANONICAL_PARENTS)
        smp = stack_samples([target], n_arm=int(opts.arm_samples), n_body=896, seed=0) if opts.sink_guard is not None \
            else None
        return guard_to_base(q[None], q_base[None], root[None], src, tgt, posed_src, layout, opts,
                             None if smp is None else (smp.rows, smp.weights, smp.n_arm),
                             body_sdf(target) if smp is not None else None)[0]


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
