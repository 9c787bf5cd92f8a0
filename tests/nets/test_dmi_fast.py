"""The fast DMI encoder path (split first layer, blocked, invalid pairs skipped) against the plain one.

The reference is ``fast=False``: the encoder's original arithmetic, kept unchanged. Inputs are fields
whose pair ids, validity and semantic columns agree the way :meth:`PairField.compute` makes them
(semantic columns looked up from the layout's coordinates by the pair's sensor indices).
"""

from __future__ import annotations

from collections import OrderedDict

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from meshret.fields.base import FieldValue, GroupField
from meshret.nets import DMIEncoder
from meshret.registry import SENSOR_LAYOUTS
from meshret.skeleton import PART_INDEX

PAPER_GROUPS = {"left_arm": ("right_arm", "head", "torso"), "right_arm": ("left_arm", "head", "torso"),
                "left_leg": ("right_leg", "torso"), "right_leg": ("left_leg", "torso")}


def consistent_field(B: int, T: int, L: int = 20, p_valid: float = 0.85, seed: int = 0,
                     garbage: float | None = 0.0) -> FieldValue:
    """A field on the paper layout: random pairs and vectors, semantics from the coordinates.

    A quarter of the observers of the first batch element have no valid pair at all (as invalid sensors
    give); ``garbage`` is written into the invalid pairs' values (the field writes 0; NaN must not leak).
    """
    g = torch.Generator().manual_seed(seed)
    layout = SENSOR_LAYOUTS.build("paper")
    coords, parts = layout.coords().float(), layout.parts().long()
    S = coords.shape[0]
    groups = OrderedDict()
    for name, targets in PAPER_GROUPS.items():
        obs = torch.nonzero(parts == PART_INDEX[name]).squeeze(1)
        K, M = obs.numel(), L * len(targets)
        tgt = torch.randint(0, S, (B, T, K, M), generator=g)
        ok = torch.rand(B, T, K, M, generator=g) < p_valid
        ok[0, :, : K // 4] = False
        geo = torch.randn(B, T, K, M, 3, generator=g) * 40.0
        c_i = coords[obs][None, None, :, None, :].expand(B, T, K, M, 3)
        c_j = coords[tgt]
        sem = torch.stack([c_i[..., 0], c_j[..., 0], c_i[..., 1], c_j[..., 1], c_i[..., 2], c_j[..., 2]], -1)
        values = torch.cat([geo, sem], -1)
        if garbage is not None:
            values = values.masked_fill(~ok[..., None], garbage)
        near = (torch.arange(M) % L) < L // 2
        groups[name] = GroupField(values, values[..., :3], ok, obs, tgt, near)
    return FieldValue(groups, ("d_n", "d_t", "d_b", "b_i", "b_j", "l_i", "l_j", "phi_i", "phi_j"), coords)


def as_plain(field: FieldValue) -> dict:
    """The same field without pair ids or coordinates (the encoder then projects pair by pair)."""
    return {k: {"values": v.values, "validity": v.validity} for k, v in field.items()}


def reference(enc: DMIEncoder, field, height) -> torch.Tensor:
    enc.fast = False
    try:
        return enc(field, height)
    finally:
        enc.fast = True


def test_paper_size_fast_path_matches_the_plain_arithmetic():
    """The acceptance check: paper sizes (d_model 256, 6 layers, 288 sensors, L = 20), max |diff| < 1e-4."""
    torch.manual_seed(0)
    enc = DMIEncoder(d_model=256, layers=6, chunk_points=262144).eval()
    field = consistent_field(2, 1)
    height = torch.tensor([170.0, 131.0])
    with torch.no_grad():
        ref = reference(enc, field, height)
        fast = enc(field, height)
        plain = enc(as_plain(field), height)  # no pair ids: the per-pair projection, blocked
    assert ref.abs().max() > 0.1  # a real signal, not zeros
    assert (fast - ref).abs().max() < 1e-4
    assert (plain - ref).abs().max() < 1e-4


@pytest.mark.parametrize("block_points", [1, 37, 100000])
def test_block_size_and_skipped_pairs_do_not_change_the_output(block_points):
    torch.manual_seed(1)
    enc = DMIEncoder(d_model=32, layers=4, block_points=block_points)
    field = consistent_field(2, 3, L=4, p_valid=0.6, garbage=float("nan"))  # NaN in every invalid pair
    height = torch.tensor([150.0, 190.0])
    with torch.no_grad():
        ref = reference(enc, consistent_field(2, 3, L=4, p_valid=0.6), height)
        out = enc(field, height)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)


def test_no_valid_pair_anywhere_gives_the_reference_output():
    enc = DMIEncoder(d_model=16, layers=3)
    field = consistent_field(1, 2, L=3)
    for g in field.values():
        g.validity.zero_()
    with torch.no_grad():
        out = enc(field, torch.ones(1) * 170)
        ref = reference(enc, field, torch.ones(1) * 170)
    assert torch.isfinite(out).all()
    torch.testing.assert_close(out, ref)


@pytest.mark.parametrize("chunk_points", [None, 50])
def test_gradients_match_the_plain_arithmetic(chunk_points):
    """Training uses the fast path too (modules, autograd; checkpointed chunks when chunk_points is set)."""
    torch.manual_seed(2)
    field = consistent_field(2, 2, L=3, p_valid=0.7)
    height = torch.tensor([160.0, 175.0])
    grads = []
    for fast in (False, True):
        torch.manual_seed(3)
        enc = DMIEncoder(d_model=24, layers=3, chunk_points=chunk_points, fast=fast)
        out = enc(field, height)
        (out * torch.linspace(-1, 1, out.numel()).reshape(out.shape)).sum().backward()
        grads.append((out.detach(), {n: p.grad.clone() for n, p in enc.named_parameters() if p.grad is not None}))
    (o0, g0), (o1, g1) = grads
    torch.testing.assert_close(o1, o0, atol=1e-5, rtol=1e-5)
    assert g0.keys() == g1.keys() and any(g.abs().max() > 0 for g in g0.values())
    for name in g0:
        torch.testing.assert_close(g1[name], g0[name], atol=1e-5, rtol=1e-4, msg=name)


def test_flops_per_frame_counts_the_linear_layers():
    """The analytic count against torch's FLOP counter on the plain path (every pair valid, one frame)
    and, frame to frame, on the fast path (which multiplies only the geometric columns per pair)."""
    torch.manual_seed(4)
    enc = DMIEncoder(d_model=32, layers=3)
    sizes = {g: (f.values.shape[2], f.values.shape[3]) for g, f in consistent_field(1, 1, L=5).items()}

    def counted(fast, T):
        enc.fast = fast
        field = consistent_field(1, T, L=5, p_valid=1.1)  # every pair valid
        for g in field.values():
            g.validity.fill_(True)
        with torch.no_grad(), FlopCounterMode(display=False) as fc:
            enc(field, torch.ones(1) * 170)
        return fc.get_total_flops()

    assert counted(False, 1) == enc.flops_per_frame(sizes, split=False)
    per_frame_fast = (counted(True, 3) - counted(True, 1)) // 2  # the per-forward table cancels
    assert per_frame_fast == enc.flops_per_frame(sizes, split=True)
    assert enc.flops_per_frame(sizes, split=True) < enc.flops_per_frame(sizes, split=False)
