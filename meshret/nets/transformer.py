"""The retargeting transformer (paper §3.4 and appendix C).

* Encoder over ``[H_B^g, H_A^f(1..T)]`` (target geometry latent as the initial token, then the
  per-frame DMI features), decoder over ``[H_A^g, motion tokens(1..T)]`` (source geometry latent,
  then the per-frame motion features): sequences of T + 1 tokens; 8 layers each, 4 heads,
  feed-forward 256 (all arguments).
* Alignment memory mask (FaceFormer, Fan et al. 2022): decoder token t ∈ 1..T attends only to
  encoder token t and encoder token 0; decoder token 0 attends to encoder token 0 only. See
  :func:`alignment_mask`.
* Decoder self-attention is left unmasked (no causal mask): retargeting is offline, each window is
  seen whole, so a frame may look at later frames.
* Output head: a Linear per frame to 22 × 6, added as a residual to Q_A. The Linear is
  zero-initialised, so an untrained network outputs Q_A exactly ("copy" retargeting) and training
  starts from the reconstruction optimum.
* Choices the paper leaves open: pre-norm layers (``norm_first``, steadier for 8-layer stacks),
  dropout 0.1 (the PyTorch default), sinusoidal positional encoding added to both sequences
  (``positional="learned"`` for a learned table of ``max_len`` rows; sinusoidal works for windows
  of any length, as inference on whole clips needs).
"""

from __future__ import annotations

import torch
from torch import nn

from ..registry import ENCODERS
from ..skeleton import NUM_JOINTS
from .pointnet import sinusoidal_encoding


def alignment_mask(T: int, device=None) -> torch.Tensor:
    """(T + 1, T + 1) bool memory mask, True = blocked (the ``nn.Transformer`` convention).

    Row = decoder (query) token, column = encoder (key) token. Row 0 sees column 0 only; row t ≥ 1
    sees columns 0 and t.
    """
    n = T + 1
    allowed = torch.eye(n, dtype=torch.bool, device=device)
    allowed[:, 0] = True
    return ~allowed


@ENCODERS.register("meshret_transformer")
class RetargetTransformer(nn.Module):
    """Encoder-decoder with the alignment mask and the zero-initialised residual rotation head.

    Shapes:
        forward(h_field (B, T, d), h_geo_tgt (B, d), h_motion (B, T, d), h_geo_src (B, d),
        q_src (B, T, 22, 6)) -> (B, T, 22, 6)
    """

    def __init__(self, d_model: int = 256, layers: int = 8, heads: int = 4, ff: int = 256, dropout: float = 0.1,
                 positional: str = "sinusoidal", max_len: int = 512, norm_first: bool = True,
                 joints: int = NUM_JOINTS, decoder_layers: int | None = None):
        super().__init__()
        if positional not in ("sinusoidal", "learned"):
            raise ValueError(f"positional must be 'sinusoidal' or 'learned', got {positional!r}")
        self.d_model = d_model
        self.joints = joints
        self.positional = positional
        self.max_len = max_len
        if positional == "learned":
            self.pos_enc = nn.Parameter(torch.randn(max_len, d_model) * 0.02)
            self.pos_dec = nn.Parameter(torch.randn(max_len, d_model) * 0.02)
        enc_layer = nn.TransformerEncoderLayer(d_model, heads, ff, dropout, batch_first=True, norm_first=norm_first)
        dec_layer = nn.TransformerDecoderLayer(d_model, heads, ff, dropout, batch_first=True, norm_first=norm_first)
        self.encoder = nn.TransformerEncoder(enc_layer, layers, norm=nn.LayerNorm(d_model) if norm_first else None,
                                             enable_nested_tensor=False)
        self.decoder = nn.TransformerDecoder(dec_layer, decoder_layers or layers,
                                             norm=nn.LayerNorm(d_model) if norm_first else None)
        self.head = nn.Linear(d_model, joints * 6)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    def _positions(self, which: str, n: int, ref: torch.Tensor) -> torch.Tensor:
        if self.positional == "sinusoidal":
            return sinusoidal_encoding(n, self.d_model, device=ref.device, dtype=ref.dtype)
        if n > self.max_len:
            raise ValueError(f"window of {n - 1} frames is longer than the learned positional table ({self.max_len - 1})")
        return (self.pos_enc if which == "enc" else self.pos_dec)[:n]

    def features(self, h_field, h_geo_tgt, h_motion, h_geo_src) -> torch.Tensor:
        """Decoder output for frames 1..T: (B, T, d)."""
        T = h_field.shape[1]
        src = torch.cat([h_geo_tgt[:, None], h_field], dim=1)
        tgt = torch.cat([h_geo_src[:, None], h_motion], dim=1)
        src = src + self._positions("enc", T + 1, src)
        tgt = tgt + self._positions("dec", T + 1, tgt)
        memory = self.encoder(src)
        out = self.decoder(tgt, memory, memory_mask=alignment_mask(T, device=src.device))
        return out[:, 1:]

    def forward(self, h_field, h_geo_tgt, h_motion, h_geo_src, q_src) -> torch.Tensor:
        B, T = q_src.shape[:2]
        delta = self.head(self.features(h_field, h_geo_tgt, h_motion, h_geo_src))
        return q_src + delta.reshape(B, T, self.joints, 6)
