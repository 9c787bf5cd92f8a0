"""The arm placement's speed: every frame beside the bundled network's output stage (every 3rd frame).

    python benchmarks/bench_placement.py [--threads 1 2] [--repeats 4] [--frames 600] [--json out.json]

Copy through :func:`meshret.nets.arm_placement.place_arms` (``Retargeter.copy().retarget(...,
place_arms=options)``) on Angry, Mousey -> Goblin_D_Shareyko from ``../shared/data/mixamo``, sensors and
the target's distance grid cached (one untimed call first). Rows: the bundled recipe's
``model.output_placement`` as shipped, and the same with ``stride: 1`` and ``arm_samples: 256`` (every
frame, the placement's default sample count). Medians over ``--repeats``, side by side in one run, with
the wrists' distance (cm) between the two outputs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data"))


def wrists(character, motion) -> torch.Tensor:
    """(T, 2, 3) the wrists' positions, cm."""
    from meshret.kinematics import forward_kinematics
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.skeleton import CANONICAL_PARENTS, JOINT_INDEX

    _, pos = forward_kinematics(rotation_6d_to_matrix(motion.rotations), motion.root, character.skeleton.offsets,
                                CANONICAL_PARENTS)
    return pos[:, [JOINT_INDEX["LeftHand"], JOINT_INDEX["RightHand"]]]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--repeats", type=int, default=4)
    p.add_argument("--frames", type=int, default=600, help="30 fps frames of the clip")
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args(argv)
    mix = SHARED / "mixamo"
    if not mix.is_dir():
        print(f"needs {mix}", file=sys.stderr)
        return 2
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    import meshret
    from meshret.config import load_recipe, to_plain
    from meshret.io.rest_align import align_to_character
    from meshret.retarget import Retargeter

    src = meshret.load_character(mix / "characters" / "Mousey.npz")
    tgt = meshret.load_character(mix / "characters" / "Goblin_D_Shareyko.npz")
    m = align_to_character(meshret.load_motion(mix / "motions" / "Mousey" / "Angry.bvh"), src).resample(30.0)
    m = m.slice(0, min(args.frames, m.num_frames))
    shipped = to_plain(load_recipe("pretrained"))["model"]["output_placement"]
    variants = {"every frame": {**shipped, "stride": 1, "arm_samples": 256}, "shipped": shipped}
    copy = Retargeter.copy()
    print(f"Copy + placement, Angry, Mousey -> Goblin_D_Shareyko, {m.num_frames} frames; shipped options {shipped}; "
          f"load {os.getloadavg()[0]:.1f}", flush=True)
    for opts in variants.values():
        copy.retarget(m.slice(0, 8), src, tgt, place_arms=opts)  # sensors, samples and distance grid cached
    rows = []
    for n in args.threads:
        torch.set_num_threads(n)
        out = {}
        for name, opts in variants.items():
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                out[name] = copy.retarget(m, src, tgt, place_arms=opts)
                times.append(time.perf_counter() - t0)
            med = statistics.median(times)
            rows.append({"threads": n, "variant": name, "median_s": med, "fps": m.num_frames / med,
                         "load": round(os.getloadavg()[0], 1)})
            print(f"  {n} thread(s) {name:>11}: median {med:.3f} s = {m.num_frames / med:7.1f} frames/s "
                  f"({', '.join(f'{x:.2f}' for x in times)})", flush=True)
        gap = (wrists(tgt, out["shipped"]) - wrists(tgt, out["every frame"])).norm(dim=-1)
        a, b = rows[-2:]
        print(f"  {n} thread(s): shipped / every frame = {b['fps'] / a['fps']:.2f}x; wrists apart by "
              f"{gap.mean():.2f} cm on average, {gap.max():.2f} cm at most", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
