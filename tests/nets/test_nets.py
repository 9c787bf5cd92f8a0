"""Networks: shapes, the copy-at-init property, the alignment mask, masking, gradients everywhere."""

from __future__ import annotations

import pytest
import torch

from meshret.errors import ConfigError, InvalidValueError
from meshret.losses import LossSet, discriminator_loss
from meshret.nets import (DMIEncoder, GeometryEncoder, MeshRetNet, MotionEncoder, PointNet, SemanticEmbedding,
                          TemporalConvDiscriminator, alignment_mask, retarget_root)
from meshret.registry import DISCRIMINATORS, ENCODERS
from tests.nets.stand_ins import FieldGroup, random_field, random_inputs

SMALL = dict(d_model=32, layers=2, heads=4, ff=32, pointnet_layers=2, motion_layers=2)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def small_net(**kw) -> MeshRetNet:
    return ENCODERS.build({"type": "meshret", **SMALL, **kw})


# --- PointNet -------------------------------------------------------------------------------------

def test_pointnet_ignores_invalid_points():
    net = PointNet(5, d_model=16, layers=3)
    x = torch.randn(3, 7, 5)
    mask = torch.rand(3, 7) < 0.6
    mask[:, 0] = True
    y = net(x, mask)
    x2 = x.clone()
    x2[~mask] = torch.randn(int((~mask).sum()), 5) * 1e3
    x3 = x.clone()
    x3[~mask] = float("nan")
    assert y.shape == (3, 16)
    torch.testing.assert_close(net(x2, mask), y)
    torch.testing.assert_close(net(x3, mask), y)


def test_pointnet_empty_set_gives_finite_zeros_and_grads():
    net = PointNet(5, d_model=16, layers=2)
    x = torch.randn(2, 4, 5, requires_grad=True)
    mask = torch.zeros(2, 4, dtype=torch.bool)
    mask[1, :2] = True
    y = net(x, mask)
    assert torch.isfinite(y).all()
    assert (y[0] == 0).all()
    y.sum().backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters())
    assert torch.isfinite(x.grad).all() and (x.grad[0] == 0).all()


def test_pointnet_default_widths_ramp():
    net = PointNet(4, d_model=256, layers=6)
    widths = [m.out_features for m in net.mlp if isinstance(m, torch.nn.Linear)]
    assert widths == [64, 64, 128, 128, 256, 256]


def test_semantic_embedding():
    emb = SemanticEmbedding()
    out = emb(torch.tensor([0.0, 17.0, 3.0]), torch.tensor([0.0, 0.5, 0.75]), torch.tensor([0.0, 1.0, 3.0]))
    assert out.shape == (3, 11)
    assert emb.bone.num_embeddings == 18 and emb.bone.embedding_dim == 8


# --- encoders -------------------------------------------------------------------------------------

def test_geometry_encoder_shape_and_mask():
    inp = random_inputs()
    enc = GeometryEncoder(d_model=32, layers=2)
    h = enc(inp["sensors_src"], inp["valid_src"], inp["coords"], inp["parts"], inp["height_src"])
    assert h.shape == (2, 32)
    s2 = inp["sensors_src"].clone()
    s2[~inp["valid_src"]] = 1e4
    torch.testing.assert_close(enc(s2, inp["valid_src"], inp["coords"], inp["parts"], inp["height_src"]), h)
    none = torch.zeros_like(inp["valid_src"])
    assert torch.isfinite(enc(inp["sensors_src"], none, inp["coords"], inp["parts"], inp["height_src"])).all()


@pytest.mark.parametrize("P", [9, 7])
def test_dmi_encoder_field_dims_and_mask(P):
    field = random_field(2, 3, P=P)
    enc = DMIEncoder(d_model=32, layers=2, field_dim=P)
    h = enc(field, torch.full((2,), 170.0))
    assert h.shape == (2, 3, 32) and torch.isfinite(h).all()
    f2 = {}
    for g, fg in field.items():
        v = fg.values.clone()
        v[~fg.validity] = float("nan")
        f2[g] = FieldGroup(v, fg.validity)
    torch.testing.assert_close(enc(f2, torch.full((2,), 170.0)), h)
    # an observer with no valid pair is masked out of the per-frame pool
    f3 = {g: FieldGroup(fg.values, torch.zeros_like(fg.validity)) for g, fg in field.items()}
    assert torch.isfinite(enc(f3, torch.full((2,), 170.0))).all()


def test_dmi_encoder_checkpointed_chunks_match():
    field = random_field(2, 3)
    enc = DMIEncoder(d_model=16, layers=2)
    h = enc(field, torch.full((2,), 170.0))
    enc.chunk_points = 7
    torch.testing.assert_close(enc(field, torch.full((2,), 170.0)), h)


def test_dmi_encoder_wrong_field_dim():
    with pytest.raises(InvalidValueError, match="field_dim"):
        DMIEncoder(d_model=16, layers=2, field_dim=7)(random_field(1, 2, P=9), torch.ones(1))
    with pytest.raises(InvalidValueError, match="left_arm"):
        DMIEncoder(d_model=16, layers=2)({}, torch.ones(1))


def test_motion_encoder_shape():
    inp = random_inputs()
    h = MotionEncoder(d_model=32, layers=2)(inp["q_src"], inp["root_src"], inp["height_src"])
    assert h.shape == (2, 4, 32)


# --- transformer ----------------------------------------------------------------------------------

@pytest.mark.parametrize("T", [1, 2, 5, 30])
def test_alignment_mask_pattern(T):
    m = alignment_mask(T)
    assert m.shape == (T + 1, T + 1) and m.dtype == torch.bool
    for i in range(T + 1):
        allowed = {j for j in range(T + 1) if not m[i, j]}
        assert allowed == ({0} if i == 0 else {0, i})


def test_alignment_mask_blocks_other_frames():
    """Decoder frame t does not depend on encoder frame u ≠ t (through cross-attention alone)."""
    net = small_net(dropout=0.0, layers=1).eval()
    tr = net.transformer
    B, T, d = 1, 4, 32
    hf, hm = torch.randn(B, T, d), torch.randn(B, T, d)
    gb, ga = torch.randn(B, d), torch.randn(B, d)
    for attn in (tr.decoder.layers[0].self_attn, tr.encoder.layers[0].self_attn):  # cut the self-attention mixing
        attn.out_proj.weight.data.zero_()
        attn.out_proj.bias.data.zero_()
    base = tr.features(hf, gb, hm, ga)
    hf2 = hf.clone()
    hf2[:, 2] += 5.0 * torch.randn(d)
    out = tr.features(hf2, gb, hm, ga)
    changed = (out - base).abs().amax(-1)[0]
    assert changed[2] > 1e-4
    assert torch.all(changed[[0, 1, 3]] < 1e-6)


# --- full network ---------------------------------------------------------------------------------

def test_meshret_shapes_copy_at_init_and_root_rule():
    inp = random_inputs()
    net = small_net()
    out = net(**inp)
    assert out["q"].shape == (2, 4, 22, 6) and out["root"].shape == (2, 4, 3)
    torch.testing.assert_close(out["q"], inp["q_src"])
    torch.testing.assert_close(out["root"], inp["root_src"] * (80.0 / 95.0))
    torch.testing.assert_close(retarget_root(inp["root_src"], inp["hip_src"], inp["hip_tgt"]), out["root"])


def test_meshret_distance_matrix_field():
    inp = random_inputs(P=7)
    out = small_net(field_dim=7)(**inp)
    assert out["q"].shape == (2, 4, 22, 6)


def test_meshret_unknown_kwarg_and_subnode():
    with pytest.raises(ConfigError, match="d_modle"):
        ENCODERS.build({"type": "meshret", "d_modle": 3})
    with pytest.raises(ConfigError, match="geometry"):
        ENCODERS.build({"type": "meshret", **SMALL, "geometry": {"type": "geometry_pointnt"}})
    net = ENCODERS.build({"type": "meshret", **SMALL, "transformer": {"positional": "learned", "max_len": 16}})
    assert net.transformer.positional == "learned"


def _toy_pred_field(field_src, q_pred):
    """A differentiable stand-in for D̂_B: the source field moved by the prediction."""
    shift = q_pred.mean(dim=(2, 3))  # (B, T)
    out = {}
    for g, fg in field_src.items():
        s = shift[..., None, None, None]
        v = torch.cat([fg.values[..., :3] * (1 + s) + s, fg.values[..., 3:]], dim=-1)
        out[g] = FieldGroup(v, fg.validity & (torch.rand_like(fg.validity.float()) < 0.9))
    return out


def test_gradients_reach_every_parameter():
    inp = random_inputs()
    net = small_net()
    torch.nn.init.normal_(net.transformer.head.weight, std=0.02)  # leave the zero init, else only the head learns
    disc = DISCRIMINATORS.build({"type": "temporal_conv", "channels": 16, "layers": 2})
    losses = LossSet({"rec": 1, "dmi": 5, "adv": 1, "ef": 1})
    out = net(**inp)
    ctx = dict(q_src=inp["q_src"], q_pred=out["q"], field_src=inp["field_src"],
               field_pred=_toy_pred_field(inp["field_src"], out["q"]), disc_fake_logits=disc(out["q"]))
    total, logs = losses(ctx)
    assert torch.isfinite(total)
    total.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name
    disc.zero_grad()
    d_loss = discriminator_loss(disc(inp["q_src"]), disc(out["q"].detach()))
    d_loss.backward()
    for name, p in disc.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_gradients_finite_at_init():
    """At init Q̂_B = Q_A exactly; the ef loss's norm must not turn that into NaN gradients."""
    inp = random_inputs()
    net = small_net()
    out = net(**inp)
    ctx = dict(q_src=inp["q_src"], q_pred=out["q"], field_src=inp["field_src"],
               field_pred=_toy_pred_field(inp["field_src"], out["q"]))
    total, _ = LossSet({"rec": 1, "dmi": 5, "ef": 1})(ctx)
    total.backward()
    assert all(torch.isfinite(p.grad).all() for p in net.parameters() if p.grad is not None)
    assert net.transformer.head.weight.grad.abs().sum() > 0


def test_discriminator_shape_and_projection():
    disc = TemporalConvDiscriminator(channels=16, layers=2)
    q = random_inputs()["q_src"]
    assert disc(q).shape == (2,)
    # scaling the 6D columns does not change the projected rotations, hence not the logits
    torch.testing.assert_close(disc(q * 3.0), disc(q))
