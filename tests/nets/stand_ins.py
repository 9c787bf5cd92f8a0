"""Random stand-ins for the sensors and DMI fields (the contract of meshret.sensors / meshret.fields)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from meshret.rotations import identity_6d


@dataclass
class FieldGroup:
    values: torch.Tensor    # (B, T, K, M, P)
    validity: torch.Tensor  # (B, T, K, M) bool

    @property
    def vectors(self) -> torch.Tensor:
        return self.values[..., :3]


GROUPS_SMALL = {"left_arm": (6, 5), "right_arm": (6, 5), "left_leg": (4, 3), "right_leg": (4, 3)}
GROUPS_PAPER = {"left_arm": (48, 60), "right_arm": (48, 60), "left_leg": (32, 40), "right_leg": (32, 40)}


def random_field(B, T, groups=GROUPS_SMALL, P=9, p_valid=0.8, generator=None):
    g = generator
    out = {}
    for name, (K, M) in groups.items():
        geo = torch.randn(B, T, K, M, P - 6, generator=g) * (30.0 if P == 9 else 0.3)
        if P == 7:
            geo = geo.abs()
        b = torch.randint(0, 18, (B, T, K, M, 2), generator=g).float()
        lphi = torch.rand(B, T, K, M, 4, generator=g) * torch.tensor([1.0, 1.0, 2 * math.pi, 2 * math.pi])
        values = torch.cat([geo, b, lphi], dim=-1)
        validity = torch.rand(B, T, K, M, generator=g) < p_valid
        out[name] = FieldGroup(values, validity)
    return out


def random_sensors(B, S=32, generator=None):
    g = generator
    sensors = torch.randn(B, S, 4, 3, generator=g)
    sensors[:, :, 0] *= 50.0
    valid = torch.rand(B, S, generator=g) < 0.9
    coords = torch.stack([torch.randint(0, 18, (S,), generator=g).float(), torch.rand(S, generator=g),
                          torch.rand(S, generator=g) * 2 * math.pi], -1)
    parts = torch.arange(S) % 6
    return sensors, valid, coords, parts


def random_inputs(B=2, T=4, S=32, groups=GROUPS_SMALL, P=9, seed=0):
    g = torch.Generator().manual_seed(seed)
    q = identity_6d(B, T, 22) + 0.3 * torch.randn(B, T, 22, 6, generator=g)
    root = torch.randn(B, T, 3, generator=g) * 10 + torch.tensor([0.0, 90.0, 0.0])
    field = random_field(B, T, groups, P, generator=g)
    s_src, v_src, coords, parts = random_sensors(B, S, generator=g)
    s_tgt, v_tgt, _, _ = random_sensors(B, S, generator=g)
    return dict(q_src=q, root_src=root, field_src=field, sensors_src=s_src, valid_src=v_src, sensors_tgt=s_tgt,
                valid_tgt=v_tgt, coords=coords, parts=parts, height_src=torch.full((B,), 170.0),
                height_tgt=torch.full((B,), 150.0), hip_src=torch.full((B,), 95.0), hip_tgt=torch.full((B,), 80.0))
