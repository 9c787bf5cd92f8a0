"""Noisy sources (issue 8): Mousey's interpenetrating clips through ``meshret retarget --refine``.

For every clip x target, and for ``--ckpt none`` and (with ``--ckpt``) a trained checkpoint, this runs
the real CLI in a subprocess (``meshret retarget ... --refine N --out X.bvh``), reads the BVH back
onto the target and compares it with Copy (the source's rotations on the target) on the same pair:

- ``pen``: arm penetration, the share of arm vertices inside the rest of the body (winding number,
  every arm vertex, every ``--stride``-th frame), and its ratio to Copy's;
- ``kept``: the share of the source's hand contacts kept (same normalised distance within half an arm
  radius), against Copy's;
- ``rot_jitter``: the angular acceleration of the joints' global rotations, rad/s², and its ratio to
  the source's (Copy's equals the source's; positional jitter is body-dependent, see
  :mod:`meshret.metrics.jitter`); ``jitter``: the height-normalised positional jitter and its ratio
  to Copy's on the same body.

    python benchmarks/bench_noisy_sources.py [--ckpt run/last.ckpt] [--steps 400] [--json out.json]

Threads: every subprocess and this process run with ``--threads`` (default 1) intra-op threads.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mixamo"


def measure(character, motion, sensors, stride: int):
    """Penetration, posed sensor points, jitter and rotation jitter of a motion on a character."""
    from meshret.kinematics import forward_kinematics
    from meshret.metrics.jitter import jitter, rotation_jitter
    from meshret.metrics.penetration import penetration
    from meshret.metrics.posing import joint_positions, pose_vertices
    from meshret.sensors import pose_sensors
    from meshret.skeleton import CANONICAL_PARENTS

    R = motion.matrices()
    idx = torch.arange(0, motion.num_frames, stride)
    pen = float(penetration(pose_vertices(character, R[idx], motion.root[idx]), character.faces,
                            character.parts).ratio.mean())
    posed = pose_sensors(sensors.as_tensor(), sensors.weights, R[None], motion.root[None],
                         character.skeleton.offsets, CANONICAL_PARENTS)[0, :, :, 0]
    jit = float(jitter(joint_positions(character, R, motion.root)[None], torch.tensor([character.height]), motion.fps))
    g, _ = forward_kinematics(R, motion.root, character.skeleton.offsets, CANONICAL_PARENTS)
    return pen, posed, jit, float(rotation_jitter(g, motion.fps))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--source", default="Mousey")
    p.add_argument("--clips", nargs="+", default=["Angry", "Gangnam Style"])
    p.add_argument("--targets", nargs="+", default=["AJ", "Sporty_Granny", "Peasant_Man", "Man"])
    p.add_argument("--ckpt", help="also run with this checkpoint (and --refine)")
    p.add_argument("--steps", type=int, default=None, help="refinement steps (default: the CLI's --refine default)")
    p.add_argument("--stride", type=int, default=2, help="penetration on every k-th frame")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads), "MKL_NUM_THREADS": str(args.threads)}

    import meshret
    from meshret.metrics.contact import kept_contact_share
    from meshret.retarget import Retargeter
    from meshret.sensors import extract_sensors
    from meshret.sensors.bones import BONE_INDEX
    from meshret.skeleton import PART_INDEX

    chars = SHARED / "characters"
    src = meshret.load_character(chars / f"{args.source}.npz")
    S_src = extract_sensors(src)
    hand = torch.isin(S_src.coords[:, 0].long(), torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]]))
    arm = (S_src.part == PART_INDEX["left_arm"]) | (S_src.part == PART_INDEX["right_arm"])
    observers, targets = hand.nonzero()[:, 0], (~arm).nonzero()[:, 0]
    models = [("none", None)] + ([("ckpt", args.ckpt)] if args.ckpt else [])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for clip in args.clips:
            path = SHARED / "motions" / args.source / f"{clip}.bvh"
            motion = meshret.load_motion(path).resample(30)
            _, posed_src, _, rj_src = measure(src, motion, S_src, args.stride)
            for tname in args.targets:
                tgt = meshret.load_character(chars / f"{tname}.npz")
                S_tgt = extract_sensors(tgt)

                def kept(posed):
                    share, _ = kept_contact_share(posed_src, posed, observers, targets, S_src.valid, S_tgt.valid,
                                                  torch.tensor(src.arm_radius), torch.tensor(tgt.arm_radius))
                    return float(share)

                copy = Retargeter.copy().retarget(motion, src, tgt)
                pen_c, posed_c, jit_c, rj_c = measure(tgt, copy, S_tgt, args.stride)
                for label, ckpt in models:
                    out = Path(tmp) / f"{clip}_{tname}_{label}.bvh"
                    cmd = [sys.executable, "-m", "meshret", "retarget", "--ckpt", ckpt or "none", "--motion", str(path),
                           "--source", str(chars / f"{args.source}.npz"), "--target", str(chars / f"{tname}.npz"),
                           "--out", str(out), "--refine"] + ([str(args.steps)] if args.steps is not None else [])
                    t0 = time.perf_counter()
                    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
                    wall = time.perf_counter() - t0
                    if proc.returncode:
                        print(proc.stderr[-3000:], file=sys.stderr)
                        return proc.returncode
                    res = meshret.load_motion(out).resample(30)
                    pen_r, posed_r, jit_r, rj_r = measure(tgt, res, S_tgt, args.stride)
                    row = {"clip": clip, "target": tname, "model": label, "frames": motion.num_frames,
                           "pen_copy": pen_c, "pen": pen_r, "pen_ratio": pen_r / max(pen_c, 1e-9),
                           "kept_copy": kept(posed_c), "kept": kept(posed_r),
                           "rot_jitter_source": rj_src, "rot_jitter_copy": rj_c, "rot_jitter": rj_r,
                           "rot_jitter_ratio": rj_r / rj_src, "jitter_copy": jit_c, "jitter": jit_r,
                           "jitter_ratio_copy": jit_r / jit_c, "wall_s": wall}
                    rows.append(row)
                    print(f"{clip:14s} -> {tname:14s} {label:4s} pen {pen_c:.3f} -> {pen_r:.3f} ({row['pen_ratio']:.2f}x) "
                          f"kept {row['kept_copy']:.2f} -> {row['kept']:.2f}  rot jitter {rj_r:.2f} / source {rj_src:.2f} "
                          f"({row['rot_jitter_ratio']:.3f}x)  jitter {jit_r:.3f} / Copy {jit_c:.3f} "
                          f"({row['jitter_ratio_copy']:.3f}x)  {wall:.0f} s", flush=True)
    for r in rows:
        r["ok"] = r["pen_ratio"] <= 0.3 and r["kept"] >= r["kept_copy"] and r["rot_jitter_ratio"] <= 1.05
    passed = [t for t in args.targets if all(r["ok"] for r in rows if r["target"] == t)]
    print(f"targets meeting the bar on every clip and model (pen <= 0.3x Copy, kept >= Copy, rotation jitter "
          f"<= 1.05x source): {len(passed)} of {len(args.targets)} ({', '.join(passed) or 'none'}); "
          f"acceptance (at least 3): {'met' if len(passed) >= 3 else 'NOT met'}")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
