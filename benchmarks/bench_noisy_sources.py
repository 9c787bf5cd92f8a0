"""Refinement on real pairs (issues 8 and 15): ``meshret retarget --refine`` against Copy, per pair.

For every clip (``PERFORMER/CLIP`` of ``../shared/data/mixamo/motions``) x target (the performer itself
left out), for ``--ckpt none`` and (with ``--ckpt``) a trained checkpoint, this runs the real CLI in a
subprocess (``meshret retarget ... --refine [N] --out X.bvh``), one at a time, reads the BVH back onto
the target and compares it with Copy (the source's rotations on the target) on the same pair:

- ``pen``: arm penetration (the metric's winding number, every arm vertex, every ``--stride``-th
  frame) and its ratio to Copy's;
- ``kept``: the share of the source's hand contacts kept; ``cerr``: the Contact Error (appendix B);
- ``hand_cos``: the hand-direction cosine with the source (:mod:`meshret.metrics.posture`);
- ``torso_max`` / ``torso_mean``: the hips' and spine's deviation from Copy, degrees (max / mean over frames);
- ``rot_jitter``: angular acceleration of the global rotations, against the source's; ``jitter``: the
  height-normalised positional jitter, against Copy's;
- ``wall``: the subprocess's wall time, and ``per20``: scaled to a 20-s clip; ``cpu``: its CPU time
  (user + system, all threads), the figure that survives a busy machine.

A row passes (issue 15) when pen <= 0.3x Copy, kept >= Copy, cerr <= Copy, hand_cos >= Copy - 0.01,
torso_max <= 10 deg, rot_jitter <= 1.05x source and jitter <= 1.05x Copy; the run passes when every
row does and the median ``per20`` is at most 20 s. ``--measure-dir DIR`` adds rows (label ``old``) for
outputs already there, named ``PERFORMER_CLIP_TARGET.bvh`` (e.g. from an older meshret), with their
times from ``DIR/times.txt`` (``PERFORMER|CLIP|TARGET|seconds`` lines) when present.

    python benchmarks/bench_noisy_sources.py [--ckpt run/last.ckpt] [--steps N] [--threads 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "mixamo"
CLIPS = ["Mousey/Angry", "Mousey/Gangnam Style", "Sporty_Granny/Hip Hop Dancing"]
TARGETS = ["Warrok_W_Kurniawan", "Mousey", "AJ", "Man", "Peasant_Man", "Sporty_Granny"]


def measure(character, motion, sensors, stride: int):
    """Penetration, posed sensor points, positional jitter, rotation jitter, joints and global rotations."""
    from meshret.kinematics import forward_kinematics
    from meshret.metrics.jitter import jitter, rotation_jitter
    from meshret.metrics.penetration import penetration
    from meshret.metrics.posing import pose_vertices
    from meshret.sensors import pose_sensors
    from meshret.skeleton import CANONICAL_PARENTS

    R = motion.matrices()
    idx = torch.arange(0, motion.num_frames, stride)
    pen = float(penetration(pose_vertices(character, R[idx], motion.root[idx]), character.faces,
                            character.parts).ratio.mean())
    posed = pose_sensors(sensors.as_tensor(), sensors.weights, R[None], motion.root[None],
                         character.skeleton.offsets, CANONICAL_PARENTS)[0, :, :, 0]
    g, j = forward_kinematics(R, motion.root, character.skeleton.offsets, CANONICAL_PARENTS)
    jit = float(jitter(j[None], torch.tensor([character.height]), motion.fps))
    return {"pen": pen, "posed": posed, "jitter": jit, "rot_jitter": float(rotation_jitter(g, motion.fps)),
            "joints": j, "glob": g}


def row_ok(r: dict) -> bool:
    return (r["pen_ratio"] <= 0.3 and r["kept"] >= r["kept_copy"] and r["cerr"] <= r["cerr_copy"] + 1e-9
            and r["hand_cos"] >= r["hand_cos_copy"] - 0.01 and r["torso_max"] <= 10.0
            and r["rot_jitter_ratio"] <= 1.05 and r["jitter_ratio_copy"] <= 1.05)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--clips", nargs="+", default=CLIPS, help="PERFORMER/CLIP names under motions/")
    p.add_argument("--targets", nargs="+", default=TARGETS)
    p.add_argument("--ckpt", help="also run with this checkpoint (and --refine)")
    p.add_argument("--no-none", action="store_true", help="skip the --ckpt none rows")
    p.add_argument("--steps", type=int, default=None, help="refinement steps (default: the CLI's --refine default)")
    p.add_argument("--stride", type=int, default=2, help="penetration on every k-th frame")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--measure-dir", help="also measure the outputs already in this folder (label 'old')")
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    env = {**os.environ, "OMP_NUM_THREADS": str(args.threads), "MKL_NUM_THREADS": str(args.threads)}

    import meshret
    from meshret.metrics.contact import contact_error, kept_contact_share
    from meshret.metrics.posture import hand_direction_cosine, torso_deviation
    from meshret.retarget import Retargeter
    from meshret.sensors import extract_sensors
    from meshret.sensors.bones import BONE_INDEX
    from meshret.skeleton import PART_INDEX

    chars = SHARED / "characters"
    models = ([] if args.no_none else [("none", None)]) + ([("ckpt", args.ckpt)] if args.ckpt else [])
    old_dir = Path(args.measure_dir) if args.measure_dir else None
    old_times = {}
    if old_dir and (old_dir / "times.txt").exists():
        for line in (old_dir / "times.txt").read_text().splitlines():
            perf, clip, tname, sec = line.split("|")
            old_times[(perf, clip, tname)] = float(sec)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for spec in args.clips:
            perf, clip = spec.split("/", 1)
            src = meshret.load_character(chars / f"{perf}.npz")
            S_src = extract_sensors(src)
            hand = torch.isin(S_src.coords[:, 0].long(), torch.tensor([BONE_INDEX["LeftHand"], BONE_INDEX["RightHand"]]))
            arm = (S_src.part == PART_INDEX["left_arm"]) | (S_src.part == PART_INDEX["right_arm"])
            observers, targets = hand.nonzero()[:, 0], (~arm).nonzero()[:, 0]
            path = SHARED / "motions" / perf / f"{clip}.bvh"
            motion = meshret.load_motion(path).resample(30)
            ms = measure(src, motion, S_src, args.stride)
            for tname in args.targets:
                if tname == perf:
                    continue
                tgt = meshret.load_character(chars / f"{tname}.npz")
                S_tgt = extract_sensors(tgt)
                contact_args = (observers, targets, S_src.valid, S_tgt.valid, torch.tensor(src.arm_radius),
                                torch.tensor(tgt.arm_radius))
                copy = Retargeter.copy().retarget(motion, src, tgt)
                mc = measure(tgt, copy, S_tgt, args.stride)

                def figures(m: dict) -> dict:
                    dev = torso_deviation(m["glob"], mc["glob"])
                    return {"pen": m["pen"], "kept": float(kept_contact_share(ms["posed"], m["posed"], *contact_args)[0]),
                            "cerr": float(contact_error(ms["posed"], m["posed"], *contact_args)[0]),
                            "hand_cos": float(hand_direction_cosine(ms["joints"], m["joints"])),
                            "torso_max": float(dev.max()), "torso_mean": float(dev.mean()),
                            "rot_jitter": m["rot_jitter"], "jitter": m["jitter"]}
                fc = figures(mc)
                runs = [(label, ckpt) for label, ckpt in models]
                if old_dir is not None and (old_dir / f"{perf}_{clip}_{tname}.bvh").exists():
                    runs.append(("old", None))
                for label, ckpt in runs:
                    if label == "old":
                        out = old_dir / f"{perf}_{clip}_{tname}.bvh"
                        wall, cpu = old_times.get((perf, clip, tname), float("nan")), float("nan")
                    else:
                        out = Path(tmp) / f"{perf}_{clip}_{tname}_{label}.bvh"
                        cmd = [sys.executable, "-m", "meshret", "retarget", "--ckpt", ckpt or "none", "--motion",
                               str(path), "--source", str(chars / f"{perf}.npz"), "--target", str(chars / f"{tname}.npz"),
                               "--out", str(out), "--refine"] + ([str(args.steps)] if args.steps is not None else [])
                        t0, c0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
                        proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
                        wall = time.perf_counter() - t0
                        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                        cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
                        if proc.returncode:
                            print(proc.stderr[-3000:], file=sys.stderr)
                            return proc.returncode
                    res = meshret.load_motion(out).resample(30)
                    fr = figures(measure(tgt, res, S_tgt, args.stride))
                    row = {"clip": f"{perf}/{clip}", "target": tname, "model": label, "frames": motion.num_frames,
                           "seconds": motion.num_frames / 30.0, "wall_s": wall, "cpu_s": cpu,
                           "per20_s": wall * 20.0 / (motion.num_frames / 30.0),
                           **{f"{k}_copy": v for k, v in fc.items()}, **fr,
                           "pen_ratio": fr["pen"] / max(fc["pen"], 1e-9), "rot_jitter_source": ms["rot_jitter"],
                           "rot_jitter_ratio": fr["rot_jitter"] / ms["rot_jitter"],
                           "jitter_ratio_copy": fr["jitter"] / fc["jitter"]}
                    row["ok"] = row_ok(row)
                    rows.append(row)
                    print(f"{perf + '/' + clip:32s} -> {tname:18s} {label:4s} pen {fc['pen']:.3f} -> {fr['pen']:.3f} "
                          f"({row['pen_ratio']:.2f}x) kept {fc['kept']:.2f} -> {fr['kept']:.2f} cerr {fc['cerr']:.3f} -> "
                          f"{fr['cerr']:.3f} hand cos {fc['hand_cos']:.3f} -> {fr['hand_cos']:.3f} torso max "
                          f"{fr['torso_max']:.1f} deg (mean {fr['torso_mean']:.1f}) rot jitter {row['rot_jitter_ratio']:.3f}x "
                          f"source, jitter {row['jitter_ratio_copy']:.3f}x Copy  {wall:.1f} s, CPU {cpu:.1f} s ({row['per20_s']:.1f} s "
                          f"per 20 s)  {'ok' if row['ok'] else 'FAIL'}", flush=True)
    for label in sorted({r["model"] for r in rows}):
        sel = [r for r in rows if r["model"] == label]
        med = statistics.median(r["per20_s"] for r in sel)
        ok = sum(r["ok"] for r in sel)
        print(f"{label}: {ok} of {len(sel)} rows meet the bar; median {med:.1f} s per 20-s clip "
              f"({'met' if ok == len(sel) and med <= 20.0 else 'NOT met'})")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
