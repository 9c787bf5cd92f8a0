"""DMI encoder: the source interaction field D_A -> per-frame features H_A^f (paper §3.4, app. C).

For every interaction group (one encoder each, as in appendix C):

1. per-sensor PointNet: each observer k of each frame is a point cloud of its M_g target pairs,
   point features ``[geo (F), embed(b_i), embed(b_j), l_i, l_j, cos φ_i, sin φ_i, cos φ_j, sin φ_j]``
   masked by the field's validity -> H^s (B, T, K_g, d_model);
2. per-frame PointNet over the K_g observer latents (an observer with no valid pair is masked)
   -> (B, T, d_model).

The group outputs are concatenated in the order of ``groups`` and mapped by a Linear to
(B, T, d_model).

``field_dim`` is P, the last axis of ``values``: its last 6 entries are the semantic coordinates
``b_i, b_j, l_i, l_j, φ_i, φ_j`` and the first ``F = P - 6`` are the geometric part: the DMI vector
d in cm (P = 9, divided by the source height when ``scale_by_height``, the default for F = 3) or
the height-normalised distance of the distance-matrix ablation (P = 7, used as is).

Memory: the per-sensor stage sees B·T·Σ K_g·M_g points (32 × 30 × 8320 ≈ 8 M at the paper's
sizes), whose activations do not fit a CPU's memory. ``chunk_points`` runs that stage in chunks of
about that many points, each under activation checkpointing while gradients are on (recomputed in
the backward pass); ``None`` (default) runs it in one piece.

Speed (``fast=True``, the default; same outputs as the plain arithmetic of ``fast=False`` up to float
rounding, tested to < 1e-4). The arithmetic is ≈ 2.1 GFLOP per frame at the paper's sizes, almost all
of it in the per-pair GEMMs (8,320 pairs × 6 layers up to 256 wide); what costs beyond it is memory
traffic, so the fast path is arranged around that:

* the first layer is split: ``W [geo; sem_i; sem_j] + b = W_geo geo + (W_i sem_i + W_j sem_j + b)``.
  The semantic bracket depends only on the (observer k, target sensor j) pair id, not on the
  frame, so it is computed once per forward as a (K_g · S, w_1) table and gathered by the field's
  ``targets`` indices (with the semantic coordinates of the field's ``coords`` or of the ``coords``
  argument). Fields without ``targets``/``coords`` (random stand-ins) project the values' own
  semantic columns pair by pair — the same numbers, just not precomputed;
* points are processed in cache-sized blocks of about ``block_points`` pairs (pair rows × channels,
  channels last, so every layer is one (points, C_in) × (C_in, C_out) GEMM), all layers of a block
  before the next: LayerNorm and ReLU then run on data in cache instead of streaming
  hundreds of MB per layer;
* invalid pairs are not computed: observers with no valid pair not at all (their latent is zeros,
  as the masked pool gives, and the per-frame stage masks them), and within an observer only its
  valid pairs (observers sorted by valid count, see :func:`~meshret.nets.blocked.pool_rows`), so the max needs no mask
  and no masked copy of the activations;
* without gradients, activations go to two reused buffers (``addmm(out=)``, in-place LayerNorm with
  its centring folded into the preceding Linear, in-place ReLU): no allocation per block.
"""

from __future__ import annotations

import functools
from typing import Mapping, Sequence

import torch
from torch import nn
from torch.utils.checkpoint import checkpoint

from ..errors import InvalidValueError
from ..fields.base import field_part
from ..registry import ENCODERS
from .blocked import Workspace, is_layer_norm, mlp_plan, pool_rows, run_mlp
from .pointnet import PointNet, SemanticEmbedding

DMI_GROUPS: tuple[str, ...] = ("left_arm", "right_arm", "left_leg", "right_leg")


@ENCODERS.register("dmi_pointnet")
class DMIEncoder(nn.Module):
    """Per-sensor then per-frame masked PointNets, one pair of them per interaction group.

    Args:
        d_model: width.
        layers: PointNet layers of each stage (paper: 6).
        field_dim: P (9 for ``dmi``, 7 for ``distance_matrix``).
        groups: group names, in the order their latents are concatenated.
        scale_by_height: divide the geometric part by the source height (default: when P - 6 = 3).
        widths: optional explicit PointNet widths (both stages; the last entry is always d_model).
        chunk_points: run the per-sensor stage in checkpointed chunks of about this many points.
        embedding: a :class:`SemanticEmbedding` to share (a new one if None).
        fast: the blocked, table-gathering evaluation (module docstring); ``False`` runs the plain
            arithmetic (kept as the reference the fast path is tested and benchmarked against).
        block_points: pairs per cache block of the fast path (speed only; the output is the same).

    Shapes:
        forward(field: {group: obj with .values (B, T, K_g, M_g, P), .validity (B, T, K_g, M_g)
        [, .observers (K_g,), .targets (B, T, K_g, M_g)]}, height (B,), coords (S, 3) optional)
        -> (B, T, d_model)
    """

    frame_local = True
    """Frame t of the output depends on frame t of the field only (no mixing across frames), so a
    clip's features may be computed once and sliced per window (:mod:`meshret.retarget` relies on it)."""

    def __init__(self, d_model: int = 256, layers: int = 6, field_dim: int = 9,
                 groups: Sequence[str] = DMI_GROUPS, scale_by_height: bool | None = None,
                 widths: Sequence[int] | None = None, chunk_points: int | None = None,
                 embedding: SemanticEmbedding | None = None, fast: bool = True, block_points: int = 2048):
        super().__init__()
        if field_dim < 7:
            raise ValueError(f"field_dim must be at least 7 (geometric part + 6 semantic coordinates), got {field_dim}")
        self.field_dim = field_dim
        self.geo_dim = field_dim - 6
        self.scale_by_height = self.geo_dim == 3 if scale_by_height is None else bool(scale_by_height)
        self.groups = list(groups)
        self.chunk_points = chunk_points
        self.fast = bool(fast)
        self.block_points = max(1, int(block_points))
        self.embedding = embedding if embedding is not None else SemanticEmbedding()
        if widths is not None:  # hidden widths are free; the last layer of each stage is d_model
            widths = [*list(widths)[:-1], d_model]
        pair_dim = self.geo_dim + 2 * self.embedding.out_dim
        self.per_sensor = nn.ModuleDict({g: PointNet(pair_dim, d_model, layers, widths) for g in self.groups})
        self.per_frame = nn.ModuleDict({g: PointNet(d_model, d_model, layers, widths) for g in self.groups})
        self.out = nn.Linear(d_model * len(self.groups), d_model)

    def flops_per_frame(self, sizes: Mapping[str, tuple[int, int]], split: bool | None = None,
                        valid: float = 1.0) -> int:
        """Multiply-add FLOPs (2 per multiply-add) of the Linear layers for one frame.

        Args:
            sizes: ``{group: (K_g, M_g)}`` observers and pair slots of every group.
            split: the first layer split (the semantic part gathered from the per-forward table, so only
                its ``F``-wide geometric part is multiplied per pair; default: ``self.fast``).
            valid: fraction of the pairs computed (the fast path skips invalid pairs; 1.0 = all).

        LayerNorm, ReLU, the max-pool, the gathers and the per-forward table (K_g · S · w_1 adds) are
        not counted: they are memory traffic, not arithmetic.
        """
        split = self.fast if split is None else split
        total = 0
        for g in self.groups:
            K, M = sizes[g]
            sensor = [m for m in self.per_sensor[g].mlp if isinstance(m, nn.Linear)]
            dims = [(self.geo_dim if split and i == 0 else m.in_features, m.out_features) for i, m in enumerate(sensor)]
            total += round(2 * K * M * valid * sum(a * b for a, b in dims))
            frame = [m for m in self.per_frame[g].mlp if isinstance(m, nn.Linear)]
            total += 2 * K * sum(m.in_features * m.out_features for m in frame)
        return total + 2 * self.out.in_features * self.out.out_features

    def pair_features(self, values: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        """(..., M, P), (...,) per-observer scale -> (..., M, P - 6 + 22) point features."""
        F = self.geo_dim
        geo = values[..., :F]
        if self.scale_by_height:
            geo = geo / scale[..., None, None]
        sem = values[..., F:F + 6]
        emb = self.embedding
        return torch.cat([
            geo, emb.embed_bone(sem[..., 0]), emb.embed_bone(sem[..., 1]), sem[..., 2:4],
            torch.cos(sem[..., 4:6]), torch.sin(sem[..., 4:6]),
        ], dim=-1)

    def _sensor_latent(self, encoder: PointNet, values, valid, scale):
        values = values.masked_fill(~valid.unsqueeze(-1), 0.0)  # garbage (NaN) in invalid pairs is dropped
        return encoder(self.pair_features(values, scale), valid)

    def semantic_table(self, name: str, coords: torch.Tensor, observers: torch.Tensor) -> torch.Tensor:
        """(K · S, w_1) first-layer projection of the semantic part of every (observer k, sensor j) pair.

        ``table[k · S + j] = W_i sem(observers[k]) + W_j sem(j) + b`` with ``sem = [embed(b), l, cos φ,
        sin φ]`` and ``W_i`` / ``W_j`` the first layer's columns of the observer's / target's features.
        """
        lin = self.per_sensor[name].mlp[0]
        F, E = self.geo_dim, self.embedding.out_dim - 3
        base = F + 2 * E
        obs_cols = [*range(F, F + E), base, base + 2, base + 4]
        tgt_cols = [*range(F + E, F + 2 * E), base + 1, base + 3, base + 5]
        coords = coords.to(lin.weight)
        sem = self.embedding(coords[:, 0], coords[:, 1], coords[:, 2])  # (S, E + 3)
        w_obs = lin.weight[:, obs_cols]
        w_tgt = lin.weight[:, tgt_cols]
        a = sem.index_select(0, observers.to(sem.device)) @ w_obs.t()  # (K, w_1)
        c = torch.addmm(lin.bias, sem, w_tgt.t())  # (S, w_1)
        return (a[:, None, :] + c[None, :, :]).reshape(-1, lin.out_features)

    def encode_group(self, name: str, values: torch.Tensor, valid: torch.Tensor, height: torch.Tensor, *,
                     observers: torch.Tensor | None = None, targets: torch.Tensor | None = None,
                     coords: torch.Tensor | None = None) -> torch.Tensor:
        """(B, T, K, M, P), (B, T, K, M), (B,) -> (B, T, d_model).

        ``observers`` (K,), ``targets`` (B, T, K, M) sensor indices and ``coords`` (S, 3) let the fast
        path gather the semantic projection from :meth:`semantic_table`.
        """
        if values.shape[-1] != self.field_dim:
            raise InvalidValueError(
                f"DMI encoder: group {name!r} has field values with P = {values.shape[-1]}, "
                f"the encoder was built with field_dim = {self.field_dim}")
        valid = valid.bool()
        if self.fast:
            h = self._sensor_latents_fast(name, values, valid, height, observers, targets, coords)
            B, T, K = valid.shape[:3]
            frame = self.per_frame[name]
            flat = h.reshape(B * T * K, -1)
            ws = None if torch.is_grad_enabled() else Workspace()
            plan = None if ws is None else mlp_plan(frame.mlp)
            pooled = pool_rows(lambda idx: run_mlp(frame.mlp, flat.index_select(0, idx), ws, plan, first=1),
                                valid.any(-1).reshape(B * T, K), frame.d_model, self.block_points, dtype=h.dtype)
            return pooled.reshape(B, T, -1)
        B, T, K, M, P = values.shape
        scale = height.to(values.dtype).reshape(B, 1, 1).expand(B, T, K)
        fn = functools.partial(self._sensor_latent, self.per_sensor[name])
        if self.chunk_points is None:
            h = fn(values, valid, scale)
        else:
            v, m, s = values.reshape(B * T * K, M, P), valid.reshape(B * T * K, M), scale.reshape(B * T * K)
            step = max(1, self.chunk_points // max(M, 1))
            parts = []
            for i in range(0, v.shape[0], step):
                args = (v[i:i + step], m[i:i + step], s[i:i + step])
                if torch.is_grad_enabled():
                    parts.append(checkpoint(fn, *args, use_reentrant=False))
                else:
                    parts.append(fn(*args))
            h = torch.cat(parts, 0).reshape(B, T, K, -1)
        return self.per_frame[name](h, valid.any(-1))

    def _sensor_latents_fast(self, name, values, valid, height, observers, targets, coords) -> torch.Tensor:
        """(B, T, K, M, P) -> (B, T, K, d_model) per-sensor latents, blocked (module docstring)."""
        B, T, K, M, P = values.shape
        enc = self.per_sensor[name]
        Fg = self.geo_dim
        v = values.reshape(B * T * K * M, P)
        per_point = T * K * M  # points per batch element: point index // per_point = b
        scale = height.to(values.dtype).reshape(B)
        use_table = observers is not None and targets is not None and coords is not None
        ws = None if torch.is_grad_enabled() else Workspace()
        if use_table:
            S = coords.shape[0]
            table = self.semantic_table(name, coords, observers)
            tgt = targets.reshape(-1).to(values.device)
            w_geo = enc.mlp[0].weight[:, :Fg].t()
            geo_all = v[:, :Fg]
            plan = None
            if ws is not None:
                centred = len(enc.mlp) > 1 and is_layer_norm(enc.mlp[1])
                if centred:  # the first LayerNorm's centring folded into the table and W_geo (see _plan)
                    table = table - table.mean(-1, keepdim=True)
                    w_geo = w_geo - w_geo.mean(-1, keepdim=True)
                plan = mlp_plan(enc.mlp[1:], centered=centred)

            def points(idx):
                geo = geo_all.index_select(0, idx)
                if self.scale_by_height:
                    geo = geo / scale.index_select(0, idx // per_point)[:, None]
                row = (idx // M) % K * S + tgt.index_select(0, idx)
                if ws is None:
                    h = torch.addmm(table.index_select(0, row), geo, w_geo)
                else:  # into a reused buffer: no fresh pages per block
                    h = torch.index_select(table, 0, row, out=ws.buffer(0, idx.shape[0], table.shape[1], table))
                    h = torch.addmm(h, geo, w_geo, out=h)
                return run_mlp(enc.mlp[1:], h, ws, plan, first=0)
        else:
            plan = None if ws is None else mlp_plan(enc.mlp)

            def points(idx):
                x = self.pair_features(v.index_select(0, idx)[:, None, :], scale.index_select(0, idx // per_point))
                return run_mlp(enc.mlp, x[:, 0], ws, plan, first=1)
        chunk = None if self.chunk_points is None or not torch.is_grad_enabled() else self.chunk_points
        out = pool_rows(points, valid.reshape(B * T * K, M), enc.d_model, self.block_points, chunk, values.dtype)
        return out.reshape(B, T, K, -1)

    def forward(self, field: Mapping, height: torch.Tensor, coords: torch.Tensor | None = None) -> torch.Tensor:
        missing = [g for g in self.groups if g not in field]
        if missing:
            raise InvalidValueError(
                f"DMI encoder: the field has no group(s) {missing}; it has {list(field)}")
        if coords is None:
            coords = getattr(field, "coords", None)
        latents = []
        for g in self.groups:
            part = field[g]
            ids = {}
            if not isinstance(part, Mapping):
                ids = {"observers": getattr(part, "observers", None), "targets": getattr(part, "targets", None)}
            latents.append(self.encode_group(g, field_part(part, "values"), field_part(part, "validity"), height,
                                             coords=coords, **ids))
        return self.out(torch.cat(latents, dim=-1))
