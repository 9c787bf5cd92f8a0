"""A retargeter light enough for a CPU: the arms' correction from Copy, read off the Copy pose's own field.

The paper's network (:class:`~meshret.nets.retargeter.MeshRetNet`) sees the source's DMI field and the
target's geometry latent and must infer, from those alone, where the target's arms would collide with
its body. Trained on this CPU it stays at Copy (its zero-initialised head never leaves the
reconstruction optimum). This network is given the answer's evidence directly and predicts only what
needs to change:

* **Inputs per frame.** The source's posed sensors and field ``D_A`` (pairs selected on the source as in
  the paper) and the *Copy* pose on the target — the source's local rotations on the target's body —
  with the same pairs' field ``D_B^copy``. Per pair: both fields' vectors over each character's height,
  and the signed distance of the observer above the target sensor's tangent plane over each character's
  arm radius (negative: inside, on the source or under Copy). Per frame: the source's and the Copy
  target's joint positions in the hips' own frame over height (hand placement), and the source's local
  rotations below the hips.
* **Pair encoder** (:class:`LightPairEncoder`, registered ``dmi_light``): the first layer of the per-pair
  MLP is split ``W [g, sem_i, sem_j] = W_g g + (W_i sem_i) + (W_j sem_j)``; the semantic products are
  computed once per sensor and gathered per pair, so per pair only the 8 geometric inputs are
  multiplied. Then a masked max over each observer's pairs and over the observers.
* **Temporal model**: a small pre-norm transformer encoder over the window's frames.
* **Output**: a residual on the eight arm joints (shoulders, upper arms, forearms, hands) only, from a
  zero-initialised head: untrained it is Copy; the hips, spine, neck, head and legs keep Copy's local
  rotations by construction (an upright source stays upright, feet stay planted).

Costs (``S = 288`` sensors, the recipe ``pretrained``: two arm groups of ``K = 48`` observers × ``M = 12``
slots (L = 4 per target part), widths 16/32/64, ``d_model`` 64, 2 layers, 30-frame windows), counted with
``torch.utils.flop_counter`` on one window: 2.2 MFLOP per frame in the network's matmuls and 1.0 MFLOP
in the sensor FK of both characters, against ≈ 2 GFLOP per frame for the paper-size ``dmi_pointnet``.
At inference the bundled recipe computes the per-frame latents on every 3rd frame only and interpolates
them (``feature_stride``), a third of that.

Shapes: see :meth:`LightRetargeterNet.forward`. Units: cm in, dimensionless features inside.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import torch
from torch import nn

from ..registry import ENCODERS
from ..skeleton import JOINT_INDEX, NUM_JOINTS
from .pointnet import SemanticEmbedding, sinusoidal_encoding

#: The joints the light network corrects; every other joint keeps Copy's local rotation.
ARM_JOINTS: tuple[str, ...] = ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand",
                               "RightShoulder", "RightArm", "RightForeArm", "RightHand")

PAIR_FEATURES = 8  # d_A / h_A (3), d_B / h_B (3), s_A / r_A, s_B / r_B


def hips_frame_positions(joints: torch.Tensor, hips_rotation: torch.Tensor, height: torch.Tensor) -> torch.Tensor:
    """Joint positions in the hips' own frame, over height.

    Args:
        joints: (B, T, N, 3) global joint positions, cm.
        hips_rotation: (B, T, 3, 3) global rotation of the hips.
        height: (B,) cm.

    Returns:
        (B, T, N, 3) ``R_hipsᵀ (p − p_hips) / h``: invariant to where the body is and which way it faces.
    """
    rel = joints - joints[:, :, :1]
    return torch.einsum("btji,btnj->btni", hips_rotation, rel) / height.reshape(-1, 1, 1, 1)


def surface_heights(posed: torch.Tensor, observers: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """Signed height of each observer above each paired target sensor's tangent plane.

    Args:
        posed: (B, T, S, 4, 3) posed sensors (rows ``[p; n; t; b]``).
        observers: (K,) observer sensor indices; targets: (B, T, K, M) target sensor indices.

    Returns:
        (B, T, K, M) ``n_j · (p_i − p_j)`` in cm (negative: the observer is behind the target's surface).
    """
    B, T, S = posed.shape[:3]
    K, M = targets.shape[-2:]
    flat = targets.reshape(B, T, K * M, 1).expand(B, T, K * M, 6)
    pn = torch.gather(posed[:, :, :, :2].reshape(B, T, S, 6), 2, flat).reshape(B, T, K, M, 2, 3)
    p_i = posed[:, :, observers, 0]  # (B, T, K, 3)
    return ((p_i[:, :, :, None] - pn[..., 0, :]) * pn[..., 1, :]).sum(-1)


@ENCODERS.register("dmi_light")
class LightPairEncoder(nn.Module):
    """Per-pair MLP with a split first layer, masked max over pairs, then over observers; per group.

    Args:
        groups: interaction groups read, in order (default: the two arm groups).
        widths: ``(w1, w2, w3)``: first layer, per-observer latent, per-frame latent of each group.
        d_model: output width.
        embedding: a :class:`SemanticEmbedding` (bone embedding) to share.

    Shapes:
        forward(geo {group: (B, T, K_g, M_g, 8)}, valid {group: (B, T, K_g, M_g) bool},
        observers {group: (K_g,)}, targets {group: (B, T, K_g, M_g)}, coords (S, 3)) -> (B, T, d_model)
    """

    def __init__(self, groups: Sequence[str] = ("left_arm", "right_arm"), widths: Sequence[int] = (32, 32, 64),
                 d_model: int = 64, embedding: SemanticEmbedding | None = None):
        super().__init__()
        w1, w2, w3 = (int(w) for w in widths)
        self.groups = list(groups)
        self.embedding = embedding if embedding is not None else SemanticEmbedding()
        sem_dim = self.embedding.out_dim
        self.geo_in = nn.ModuleDict({g: nn.Linear(PAIR_FEATURES, w1) for g in self.groups})
        self.sem_obs = nn.ModuleDict({g: nn.Linear(sem_dim, w1, bias=False) for g in self.groups})
        self.sem_tgt = nn.ModuleDict({g: nn.Linear(sem_dim, w1, bias=False) for g in self.groups})
        self.pair_out = nn.ModuleDict({g: nn.Linear(w1, w2) for g in self.groups})
        self.observer_out = nn.ModuleDict({g: nn.Linear(w2 + w1, w3) for g in self.groups})
        self.out = nn.Linear(w3 * len(self.groups), d_model)

    def semantic(self, coords: torch.Tensor) -> torch.Tensor:
        """(S, 3) semantic coordinates ``(b, l, φ)`` -> (S, sem_dim) sensor features."""
        return self.embedding(coords[:, 0], coords[:, 1], coords[:, 2])

    def encode_group(self, g: str, geo, valid, observers, targets, sem) -> torch.Tensor:
        """(B, T, K, M, 8), (B, T, K, M), (K,), (B, T, K, M), (S, sem_dim) -> (B, T, w3)."""
        obs_bias = self.sem_obs[g](sem[observers])  # (K, w1): once per observer
        tgt_table = self.sem_tgt[g](sem)  # (S, w1): once per sensor
        h = torch.relu(self.geo_in[g](geo) + obs_bias[:, None] + tgt_table[targets])
        # ReLU outputs are >= 0, so zeroing invalid pairs before the max drops them (a set with no
        # valid pair pools to zeros) without a -inf fill over the largest tensor of the network
        h = (torch.relu(self.pair_out[g](h)) * valid[..., None]).amax(-2)  # (B, T, K, w2)
        seen = valid.any(-1, keepdim=True)  # (B, T, K, 1)
        h = torch.cat([h, obs_bias.expand(*h.shape[:-1], -1)], -1)
        return (torch.relu(self.observer_out[g](h)) * seen).amax(-2)

    def forward(self, geo: Mapping, valid: Mapping, observers: Mapping, targets: Mapping,
                coords: torch.Tensor) -> torch.Tensor:
        sem = self.semantic(coords)
        latents = [self.encode_group(g, geo[g], valid[g], observers[g], targets[g], sem) for g in self.groups]
        return self.out(torch.cat(latents, -1))


def validated_placement(node: dict | None, path: str) -> dict | None:
    """A recipe's placement node as a plain dict, checked against
    :class:`~meshret.nets.arm_placement.PlacementOptions` (a wrong key fails when the recipe is built)."""
    if node is None:
        return None
    from ..errors import ConfigError
    from .arm_placement import PlacementOptions

    node = dict(node)
    try:
        PlacementOptions(**node)
    except TypeError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    return node


@ENCODERS.register("meshret_light")
class LightRetargeterNet(nn.Module):
    """Arm corrections from Copy, predicted from the source's and the Copy pose's fields (see the module).

    Args:
        d_model, layers, heads, ff, dropout: the temporal transformer.
        widths: the pair encoder's widths (see :class:`LightPairEncoder`).
        groups: interaction groups read (must be groups of the recipe's field).
        clamp: features are clipped to ``±clamp`` (a pair far away says little; its scale should not
            dominate).
        field_dim, pointnet_layers, chunk_points: accepted and ignored, so the base recipe's model
            node can be inherited.
        output_placement: :class:`~meshret.nets.arm_placement.PlacementOptions` of the arm placement that
            :class:`meshret.retarget.Retargeter` runs over the whole clip after this network (its output
            stage at inference; it has no weights and is not trained through), or None: none.
        feature_stride: frames; at inference (:class:`meshret.retarget.Retargeter`) the per-frame latents
            (:meth:`frame_features`) are computed on every n-th frame and interpolated linearly between
            them, the temporal head still on every frame (1: every frame; training always reads every frame).
    """

    #: the task gives this network the Copy pose's sensors, field and joints (see MeshRetTask.retarget)
    reads_copy_pose = True

    def __init__(self, d_model: int = 64, layers: int = 2, heads: int = 4, ff: int = 128, dropout: float = 0.0,
                 widths: Sequence[int] = (32, 32, 64), groups: Sequence[str] = ("left_arm", "right_arm"),
                 clamp: float = 4.0, field_dim: int | None = None, pointnet_layers: int | None = None,
                 chunk_points: int | None = None, output_placement: dict | None = None, feature_stride: int = 1):
        super().__init__()
        self.output_placement = validated_placement(output_placement, "model.output_placement")
        if isinstance(feature_stride, bool) or not isinstance(feature_stride, int) or feature_stride < 1:
            from ..errors import ConfigError

            raise ConfigError(f"model.feature_stride: expected a whole number of frames >= 1, got {feature_stride!r}")
        self.feature_stride = feature_stride
        self.groups = list(groups)
        self.clamp = float(clamp)
        self.pairs = LightPairEncoder(self.groups, widths, d_model)
        pose_in = (NUM_JOINTS - 1) * 6 + 2 * NUM_JOINTS * 3 + 2
        self.pose = nn.Sequential(nn.Linear(pose_in, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.mix = nn.Linear(2 * d_model, d_model)
        layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout, batch_first=True, norm_first=True)
        self.temporal = nn.TransformerEncoder(layer, layers, norm=nn.LayerNorm(d_model), enable_nested_tensor=False)
        self.register_buffer("arm_joints", torch.tensor([JOINT_INDEX[j] for j in ARM_JOINTS]), persistent=False)
        self.head = nn.Linear(d_model, len(ARM_JOINTS) * 6)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def placement_options(self) -> dict | None:
        """The output stage's options (what ``Retargeter.retarget(place_arms=...)`` takes), or None."""
        return dict(self.output_placement) if self.output_placement is not None else None

    def pair_features(self, field_src, field_copy, posed_src, posed_copy, height_src, height_tgt, radius_src,
                      radius_tgt):
        """Per-group (B, T, K, M, 8) features, validity, observers and targets."""
        geo, valid, obs, tgt = {}, {}, {}, {}
        hs, ht = height_src.reshape(-1, 1, 1, 1, 1), height_tgt.reshape(-1, 1, 1, 1, 1)
        rs, rt = radius_src.reshape(-1, 1, 1, 1), radius_tgt.reshape(-1, 1, 1, 1)
        for g in self.groups:
            a, b = field_src[g], field_copy[g]
            ok = a.validity.bool() & b.validity.bool()
            sa = surface_heights(posed_src, a.observers, a.targets) / rs
            sb = surface_heights(posed_copy, b.observers, b.targets) / rt
            f = torch.cat([a.vectors / hs, b.vectors / ht, sa[..., None], sb[..., None]], -1)
            f = f.clamp(-self.clamp, self.clamp).masked_fill(~ok[..., None], 0.0)
            geo[g], valid[g], obs[g], tgt[g] = f, ok, a.observers, a.targets
        return geo, valid, obs, tgt

    #: every step before the temporal transformer reads one frame only (see :meth:`frame_features`), so
    #: a whole clip's features can be computed once and cut into windows (meshret.retarget does)
    frame_local = True

    def frame_features(self, q_src, field_src, coords, height_src, height_tgt, *, posed_src, posed_copy, field_copy,
                       joints_src, joints_copy, hips_rotation, radius_src, radius_tgt) -> torch.Tensor:
        """(B, T, d_model) per-frame latents: pair features pooled and mixed with the pose features.

        Frame ``t`` of the output reads frame ``t`` of the inputs only (arguments as :meth:`forward`).
        """
        B, T = q_src.shape[:2]
        geo, valid, obs, tgt = self.pair_features(field_src, field_copy, posed_src, posed_copy, height_src,
                                                  height_tgt, radius_src, radius_tgt)
        h_pairs = self.pairs(geo, valid, obs, tgt, coords)
        ratio = torch.stack([height_tgt / height_src, radius_tgt / radius_src], -1).log()  # (B, 2)
        pose = torch.cat([q_src[:, :, 1:].flatten(2),
                          hips_frame_positions(joints_src, hips_rotation, height_src).flatten(2),
                          hips_frame_positions(joints_copy, hips_rotation, height_tgt).flatten(2),
                          ratio[:, None].expand(B, T, 2)], -1)
        return self.mix(torch.cat([h_pairs, self.pose(pose)], -1))

    def temporal_head(self, h, q_src, root_src, hip_src, hip_tgt, q_base=None) -> dict[str, torch.Tensor]:
        """The window's output from its per-frame latents ``h`` (B, T, d_model) (:meth:`frame_features`):
        positional encoding, the temporal transformer and the arm residual on ``q_src`` (B, T, 22, 6), or on
        ``q_base`` (B, T, 22, 6) where given (a placed pose, :mod:`meshret.nets.after_stage`)."""
        from .retargeter import retarget_root

        q = self.arm_residual(self.temporal_latents(h), q_src if q_base is None else q_base)
        return {"q": q, "root": retarget_root(root_src, hip_src, hip_tgt)}

    def temporal_latents(self, h: torch.Tensor) -> torch.Tensor:
        """(B, T, d_model) per-frame latents -> (B, T, d_model) after the positional encoding and the
        temporal transformer (what the heads read)."""
        T = h.shape[1]
        return self.temporal(h + sinusoidal_encoding(T, h.shape[-1], device=h.device, dtype=h.dtype)[None])

    def arm_residual(self, z: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """(B, T, 22, 6) ``q`` with the head's residual on the eight arm joints, read off the temporal
        latents ``z`` (B, T, d_model)."""
        B, T = q.shape[:2]
        return q.index_add(2, self.arm_joints, self.head(z).reshape(B, T, len(ARM_JOINTS), 6))

    def forward(self, q_src, root_src, field_src, sensors_src, valid_src, sensors_tgt, valid_tgt, coords, parts,
                height_src, height_tgt, hip_src, hip_tgt, *, posed_src, posed_copy, field_copy, joints_src,
                joints_copy, hips_rotation, radius_src, radius_tgt, q_base=None, **head_inputs) -> dict[str, torch.Tensor]:
        """Arm-corrected rotations.

        Args:
            q_src: (B, T, 22, 6) source local rotations; root_src (B, T, 3) cm.
            field_src, field_copy: the source's and the Copy pose's fields on the same pairs
                ({group: GroupField}, vectors (B, T, K, M, 3) cm).
            posed_src, posed_copy: (B, T, S, 4, 3) posed sensors of the source and of Copy on the target.
            joints_src, joints_copy: (B, T, 22, 3) global joint positions, cm; hips_rotation (B, T, 3, 3)
                (the same for both: Copy keeps the root's rotation).
            height_src, height_tgt, hip_src, hip_tgt, radius_src, radius_tgt: (B,) cm.
            q_base: (B, T, 22, 6) the pose the residual is added to, or None: ``q_src`` (Copy); the
                "Copy" inputs above then describe it (:func:`meshret.inference.copy_pose_inputs`).
            head_inputs: passed on to :meth:`temporal_head` (a subclass's own, e.g. ``offsets_tgt`` of
                :mod:`meshret.nets.light_ik`).
            The remaining arguments are the paper network's and are not read.

        Returns:
            ``{"q": (B, T, 22, 6), "root": (B, T, 3)}``; ``root`` is the Copy root (see
            :func:`~meshret.nets.retargeter.retarget_root`).
        """
        h = self.frame_features(q_src, field_src, coords, height_src, height_tgt, posed_src=posed_src,
                                posed_copy=posed_copy, field_copy=field_copy, joints_src=joints_src,
                                joints_copy=joints_copy, hips_rotation=hips_rotation, radius_src=radius_src,
                                radius_tgt=radius_tgt)
        return self.temporal_head(h, q_src, root_src, hip_src, hip_tgt, q_base, **head_inputs)
