"""The naive all-pairs field: rotate every observer/target pair into the observer frame, then select.

Reference for tests and the benchmark (``benchmarks/bench_dmi.py``): it builds the full
``(B, T, K, N_p, 3)`` vectors of every pair of a group, picks the nearest / farthest by the vectors'
norms with a full sort, and gathers. Same output as ``field(posed, valid, ...)`` up to ties; it is
what :class:`~meshret.fields.base.PairField` avoids (top-k on distances first, then only the kept pairs
are rotated).
"""

from __future__ import annotations

from collections import OrderedDict

import torch

from ..skeleton import PART_INDEX
from .base import FieldValue, GroupField, PairField, _check, _gather_valid


def naive_field(field: PairField, posed: torch.Tensor, valid: torch.Tensor, coords=None, parts=None,
                height=None) -> FieldValue:
    """All-pairs version of ``field(posed, valid, coords, parts, height)``."""
    posed, valid = _check(posed, valid)
    parts, coords = field._resolve(parts, coords)
    parts, coords = parts.to(posed.device), coords.to(posed.device, posed.dtype)
    B, T = posed.shape[:2]
    out = OrderedDict()
    for name, targets in field.groups.items():
        obs = torch.nonzero(parts == PART_INDEX[name]).squeeze(1)
        K = obs.numel()
        p_i, f_i = posed[:, :, obs, 0], posed[:, :, obs, 1:]
        idx_all, geo_all, near_all = [], [], []
        for part in targets:
            cols = torch.nonzero(parts == PART_INDEX[part]).squeeze(1)
            N = cols.numel()
            p_j = posed[:, :, cols, 0][:, :, None].expand(B, T, K, N, 3)
            geo = field.geometry(p_i, f_i, p_j, height)  # every pair
            delta = p_j - p_i[:, :, :, None]
            dist = delta.norm(dim=-1)
            vt = valid[:, cols][:, None, None, :].expand(B, T, K, N)
            n_valid = int(valid[:, cols].sum(-1).min()) if N else 0
            order_near = torch.sort(dist.masked_fill(~vt, float("inf")), dim=-1).indices
            order_far = torch.sort(dist.masked_fill(~vt, float("-inf")), dim=-1, descending=True).indices
            sel = torch.cat([order_near[..., :field.n_near], order_far[..., :field.n_far]], -1)
            if sel.shape[-1] != field.L or n_valid < field.L:
                raise ValueError("naive_field: every target part needs at least L valid sensors")
            idx_all.append(cols[sel])
            geo_all.append(torch.gather(geo, 3, sel[..., None].expand(*sel.shape, geo.shape[-1])))
            near_all.append(torch.arange(field.L, device=posed.device) < field.n_near)
        tgt = torch.cat(idx_all, -1)
        geo = torch.cat(geo_all, -2)
        ok = valid[:, obs][:, None, :, None] & _gather_valid(valid, tgt)
        c_j = coords[tgt]  # straightforward per-pair gather (the field uses a table instead)
        c_i = coords[obs][None, None, :, None, :].expand_as(c_j)
        sem = torch.stack([c_i[..., 0], c_j[..., 0], c_i[..., 1], c_j[..., 1], c_i[..., 2], c_j[..., 2]], dim=-1)
        values = torch.cat([geo, sem], -1) * ok[..., None].to(posed.dtype)
        out[name] = GroupField(values, values[..., :geo.shape[-1]], ok, obs, tgt, torch.cat(near_all))
    return FieldValue(out, field.columns)
