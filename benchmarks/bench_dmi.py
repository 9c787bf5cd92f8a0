"""DMI field benchmark: top-k selection first vs the naive all-pairs path, side by side.

    python benchmarks/bench_dmi.py [--batch 32] [--frames 30] [--repeats 5] [--threads 2] [--device cpu]

A batch of ``--batch`` clips × ``--frames`` frames of posed ``paper`` sensors (Mousey's sensors when
the shared data is present, else random sensors with the same layout), float32. Reported: median
wall time and frames/s of

- ``sensor FK``: :func:`meshret.sensors.pose_sensors`;
- ``top-k``: ``DMIField()(posed, valid, coords)`` (cdist + topk on distances, rotate the kept pairs);
- ``naive``: :func:`meshret.fields.naive_field` (rotate every observer/target pair, sort, gather);

and the speed-up of top-k over naive. Same call, same machine, same inputs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data")) / "mixamo" / "characters"


def _sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def _time(fns, repeats, device):
    """Median seconds of each function, measured interleaved (a load spike on a shared machine hits all)."""
    for fn in fns:
        fn()  # warm up
    ts = [[] for _ in fns]
    for _ in range(repeats):
        for k, fn in enumerate(fns):
            _sync(device)
            t = time.perf_counter()
            fn()
            _sync(device)
            ts[k].append(time.perf_counter() - t)
    return [statistics.median(x) for x in ts]


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)

    import roma

    import meshret
    from meshret.fields import DMIField, naive_field
    from meshret.sensors import extract_sensors, pose_sensors
    from meshret.sensors.layouts import as_layout

    layout = as_layout("paper")
    B, T = args.batch, args.frames
    g = torch.Generator().manual_seed(0)
    path = DATA / "Mousey.npz"
    if path.exists():
        ch = meshret.load_character(path)
        s = extract_sensors(ch, layout)
        sensors, weights, valid, offsets, parents = s.as_tensor(), s.weights, s.valid, ch.skeleton.offsets, \
            ch.skeleton.parents
        source = f"Mousey sensors ({s.num_valid}/288 valid)"
    else:
        print(f"note: no Mixamo data at {DATA}; random sensors")
        from meshret.skeleton import CANONICAL_PARENTS

        sensors = torch.randn(288, 4, 3, generator=g)
        sensors[:, 0] *= 30
        sensors[:, 1:] = torch.linalg.qr(sensors[:, 1:])[0]
        weights = torch.softmax(torch.randn(288, 22, generator=g) * 3, -1)
        valid = torch.rand(288, generator=g) < 0.93
        offsets, parents = torch.randn(22, 3, generator=g) * 10, list(CANONICAL_PARENTS)
        source = "random sensors"
    t = torch.linspace(0, 1, T)[None, :, None, None]
    a = torch.randn(B, 1, 22, 3, generator=g) * 0.5
    rot = roma.rotvec_to_rotmat(a * torch.sin(6 * t + a)).to(device)
    root = (torch.randn(B, T, 3, generator=g) * 5).to(device)
    sensors, weights, valid, offsets = (x.to(device) for x in (sensors, weights, valid, offsets))
    coords = layout.coords().to(device)
    field = DMIField()

    posed = pose_sensors(sensors, weights, rot, root, offsets, parents)
    vb = valid[None].expand(B, -1)
    fast = field(posed, vb, coords)
    slow = naive_field(field, posed, vb, coords)
    agree = sum(int(((fast[k].targets == slow[k].targets) | ~fast[k].validity).all(-1).sum()) for k in fast)
    rows = sum(int(fast[k].validity[..., 0].numel()) for k in fast)

    t_fk, t_fast, t_slow = _time([lambda: pose_sensors(sensors, weights, rot, root, offsets, parents),
                                  lambda: field(posed, vb, coords),
                                  lambda: naive_field(field, posed, vb, coords)], args.repeats, device)
    frames = B * T
    print(f"device {device}, torch threads {torch.get_num_threads()}, {source}; batch {B} clips x {T} frames, "
          f"L = {field.L}, float32, median of {args.repeats} interleaved runs")
    print(f"{'path':10s} {'ms/batch':>10s} {'frames/s':>10s}")
    for name, tt in (("sensor FK", t_fk), ("top-k", t_fast), ("naive", t_slow)):
        print(f"{name:10s} {1e3 * tt:10.1f} {frames / tt:10.0f}")
    print(f"top-k / naive speed-up: {t_slow / t_fast:.2f}x; observer rows with identical selections: "
          f"{agree}/{rows}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
