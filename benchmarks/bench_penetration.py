"""Penetration metric benchmark: median ms per frame on a real Mixamo character.

    python benchmarks/bench_penetration.py [--character Mousey] [--clip Angry] [--frames 1000]
                                           [--step 16] [--repeats 3] [--threads 2] [--exact-frames 2]

Poses ``--frames`` frames of the clip (the clip is looped when shorter; the rest T-pose when the
BVH is absent) on the character, then times :func:`meshret.metrics.penetration.penetration` over
chunks of ``--step`` frames (the arm / body split is prepared once, outside the timing, as
:class:`~meshret.metrics.accumulators.PenetrationRatio` does). Reported: median wall ms/frame and
process CPU ms/frame over the chunks, the projected time for the whole clip, the mean ratio, and,
on ``--exact-frames`` frames, the disagreement of the fast winding tree with brute-force winding
numbers (all body triangles at every arm vertex) and the brute-force ms/frame.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch: idle threads must not spin on a shared CPU

import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data")) / "mixamo"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--character", default="Mousey")
    ap.add_argument("--clip", default="Angry")
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--step", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--exact-frames", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    import meshret
    from meshret.metrics.penetration import penetration, split_body
    from meshret.metrics.posing import pose_motion, pose_vertices, rest_pose
    from meshret.metrics.winding import winding_number_exact

    character = meshret.load_character(DATA / "characters" / f"{args.character}.npz")
    bvh = DATA / "motions" / args.character / f"{args.clip}.bvh"
    if bvh.exists():
        posed = pose_motion(character, meshret.load_motion(bvh))
        source = f"{bvh.name} ({posed.shape[0]} frames)"
    else:
        posed = pose_vertices(character, *rest_pose(character, 1))
        source = "rest pose (BVH absent)"
    reps = -(-args.frames // posed.shape[0])
    posed = posed.repeat(reps, 1, 1)[:args.frames].contiguous()
    t0 = time.perf_counter()
    split = split_body(character.faces, character.parts, character.vertices)
    prep = time.perf_counter() - t0

    walls, cpus, ratios = [], [], []
    for rep in range(args.repeats):
        for s in range(0, posed.shape[0], args.step):
            chunk = posed[s:s + args.step]
            w0, c0 = time.perf_counter(), time.process_time()
            r = penetration(chunk, character.faces, character.parts, character.arm_radius, split=split,
                            frames_per_step=args.step)
            walls.append((time.perf_counter() - w0) / chunk.shape[0] * 1e3)
            cpus.append((time.process_time() - c0) / chunk.shape[0] * 1e3)
            if rep == 0:
                ratios.append(r.ratio)
    ratio = torch.cat(ratios)
    med = statistics.median(walls)
    print(f"{character.name}: {character.num_vertices} vertices, {len(split.arm_index)} arm vertices, "
          f"{split.faces.shape[0] - split.num_cap_faces} body faces + {split.num_cap_faces} cap faces; "
          f"clip: {source}; threads {args.threads}")
    print(f"split + tree prepared once: {prep * 1e3:.0f} ms")
    print(f"penetration: median {med:.1f} ms/frame wall (CPU {statistics.median(cpus):.1f} ms/frame), "
          f"{args.frames} frames ~ {med * args.frames / 1e3:.1f} s; mean ratio {ratio.mean():.4f}")
    if args.exact_frames:
        idx = torch.linspace(0, posed.shape[0] - 1, args.exact_frames).long()
        fast = penetration(posed[idx], character.faces, character.parts, split=split)
        t0 = time.perf_counter()
        ext = split.extend(posed[idx])
        exact = torch.stack([winding_number_exact(ext[i, split.arm_index], ext[i], split.faces)
                             for i in range(len(idx))])
        t_exact = (time.perf_counter() - t0) / len(idx) * 1e3
        diff = (fast.winding - exact).abs().max().item()
        flips = ((fast.winding > 0.5) != (exact > 0.5)).sum().item()
        print(f"brute force on {len(idx)} frames: {t_exact:.0f} ms/frame; fast vs exact: max |dw| {diff:.4f}, "
              f"{flips} of {exact.numel()} vertices classified differently")


if __name__ == "__main__":
    main()
