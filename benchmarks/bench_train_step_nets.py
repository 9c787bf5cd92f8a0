"""Parameter count and forward+backward time of the MeshRet networks at the paper's sizes.

Random inputs with the data contract's shapes: B × T frames, S = 288 sensors, interaction groups
K = 48/48/32/32 observers × M = 60/60/40/40 targets, P = 9 (``dmi``). The generator step is
MeshRetNet forward + rec + ef + adv (discriminator on Q̂_B) backward; the DMI loss is left out
because its D̂_B needs the sensor FK (the full training-step benchmark adds it). The discriminator
step is discriminator_loss(real, detached fake) forward + backward.

The DMI per-sensor stage sees B·T·Σ K·M ≈ 8 M points at B = 32, T = 30; kept whole its
activations need far more memory than a CPU box has, so by default it runs in checkpointed chunks
(``--chunk-points``, 0 to run it whole).

    python benchmarks/bench_train_step_nets.py                 # paper sizes, B 32, T 30, 2 threads
    python benchmarks/bench_train_step_nets.py --batch 4 --repeats 2
    python benchmarks/bench_train_step_nets.py --device cuda --chunk-points 0
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from meshret.losses import LossSet, discriminator_loss  # noqa: E402
from meshret.nets import MeshRetNet, TemporalConvDiscriminator  # noqa: E402
from meshret.rotations import identity_6d  # noqa: E402

GROUPS = {"left_arm": (48, 60), "right_arm": (48, 60), "left_leg": (32, 40), "right_leg": (32, 40)}


class Group:
    def __init__(self, values, validity):
        self.values, self.validity = values, validity

    @property
    def vectors(self):
        return self.values[..., :3]


def inputs(B, T, S, device):
    g = torch.Generator().manual_seed(0)
    field = {}
    for name, (K, M) in GROUPS.items():
        d = torch.randn(B, T, K, M, 3, generator=g) * 30
        b = torch.randint(0, 18, (B, T, K, M, 2), generator=g).float()
        lphi = torch.rand(B, T, K, M, 4, generator=g) * torch.tensor([1, 1, 2 * math.pi, 2 * math.pi])
        field[name] = Group(torch.cat([d, b, lphi], -1).to(device), (torch.rand(B, T, K, M, generator=g) < 0.9).to(device))

    def sensors():
        s = torch.randn(B, S, 4, 3, generator=g)
        s[:, :, 0] *= 50
        return s.to(device), (torch.rand(B, S, generator=g) < 0.9).to(device)

    s_src, v_src = sensors()
    s_tgt, v_tgt = sensors()
    coords = torch.stack([torch.arange(S) // 16 % 18, torch.rand(S, generator=g), torch.rand(S, generator=g) * 6.28], -1)
    full = lambda v: torch.full((B,), v, device=device)  # noqa: E731
    return dict(q_src=(identity_6d(B, T, 22) + 0.1 * torch.randn(B, T, 22, 6, generator=g)).to(device),
                root_src=(torch.randn(B, T, 3, generator=g) * 10).to(device), field_src=field,
                sensors_src=s_src, valid_src=v_src, sensors_tgt=s_tgt, valid_tgt=v_tgt,
                coords=coords.float().to(device), parts=(torch.arange(S) % 6).to(device),
                height_src=full(170.0), height_tgt=full(150.0), hip_src=full(95.0), hip_tgt=full(80.0))


def count(module):
    return sum(p.numel() for p in module.parameters())


def sync(device):
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--sensors", type=int, default=288)
    ap.add_argument("--d-model", type=int, default=256)
    ap.add_argument("--layers", type=int, default=8)
    ap.add_argument("--heads", type=int, default=4)
    ap.add_argument("--ff", type=int, default=256)
    ap.add_argument("--pointnet-layers", type=int, default=6)
    ap.add_argument("--chunk-points", type=int, default=65536, help="0: run the DMI per-sensor stage whole")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=1)
    ap.add_argument("--warmup", type=int, default=0)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--plain", action="store_true", help="the DMI encoder's plain arithmetic (fast=False)")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)

    net = MeshRetNet(d_model=a.d_model, layers=a.layers, heads=a.heads, ff=a.ff, pointnet_layers=a.pointnet_layers,
                     chunk_points=a.chunk_points or None).to(a.device)
    net.dmi.fast = not a.plain
    disc = TemporalConvDiscriminator().to(a.device)
    losses = LossSet({"rec": 1, "adv": 1, "ef": 1})
    params = {"total": count(net), **{n: count(m) for n, m in net.named_children()}, "discriminator": count(disc)}
    print("parameters:", json.dumps(params))

    inp = inputs(a.batch, a.frames, a.sensors, a.device)
    points = a.batch * a.frames * sum(K * M for K, M in GROUPS.values())
    print(f"batch {a.batch} x {a.frames} frames, S {a.sensors}, DMI pairs per step {points:,}, "
          f"threads {torch.get_num_threads()}, device {a.device}, chunk_points {a.chunk_points or None}")

    def gen_step():
        net.zero_grad(set_to_none=True)
        out = net(**inp)
        total, _ = losses({"q_src": inp["q_src"], "q_pred": out["q"], "disc_fake_logits": disc(out["q"])})
        total.backward()
        return out

    def disc_step(out):
        disc.zero_grad(set_to_none=True)
        discriminator_loss(disc(inp["q_src"]), disc(out["q"].detach())).backward()

    for _ in range(a.warmup):
        disc_step(gen_step())
    times_g, times_d = [], []
    for _ in range(a.repeats):
        sync(a.device)
        t0 = time.perf_counter()
        out = gen_step()
        sync(a.device)
        t1 = time.perf_counter()
        disc_step(out)
        sync(a.device)
        times_g.append(t1 - t0)
        times_d.append(time.perf_counter() - t1)
    result = {
        "generator_fwd_bwd_s": min(times_g), "discriminator_fwd_bwd_s": min(times_d),
        "generator_times_s": [round(t, 3) for t in times_g],
        "peak_rss_gib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20,
        "batch": a.batch, "frames": a.frames, "params": params["total"], "device": a.device,
        "dmi_encoder": "plain" if a.plain else "fast", "threads": torch.get_num_threads(),
        "load": round(os.getloadavg()[0], 1),
    }
    if a.device.startswith("cuda"):
        result["peak_cuda_gib"] = torch.cuda.max_memory_allocated() / 2**30
    print(json.dumps(result))


if __name__ == "__main__":
    main()
