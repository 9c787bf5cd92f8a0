"""Issue 14's acceptance: the shipped network alone (no refine) against Copy on held-out real pairs.

Sources are the held-out clips performed by the Mixamo performers (Mousey, Sporty_Granny) in
``../shared/data/mixamo``; targets the held-out characters. Whole clips at 30 fps. Per pair and row
(Copy, model): penetration (% of arm vertices inside the body), contact error (appendix B), kept
contacts (share of the source's hand contacts kept), jitter, hand-direction cosine (hand-to-head and
hand-to-other-hand directions, source vs output) and the hips/spine deviation from Copy (degrees, the
largest over frames). A pair passes when: penetration <= 0.75x Copy, contact error <= 0.7x Copy, kept
contacts >= Copy, jitter <= 1.05x Copy, hand cosine >= Copy - 0.01, torso deviation <= 10 deg. The
same bar is also read on the set as a whole (``pooled``: the means over the pairs, as the paper pools
its test set). A network with its own output stage (``placement_options``) gets the rows ``network``
(the network without that stage) and ``Copy+stage`` (Copy through that stage) too.

Beside the network: ``--place-arms`` adds the rows model+place and Copy+place (the analytic arm
placement), ``--refine N`` the row Copy+refine (and with ``--place-arms`` Copy+place+refine: the
teacher the bundled network learns from, :mod:`meshret.teacher`), ``--no-model`` leaves the network out.
``--unpaired DIR`` takes the sources from the BVH clips in DIR instead (each put on each performer the way
the ``bvh_clips`` dataset puts a clip on a performer; ``../shared/data/bvh/cmu``: clips never trained on
and never used to choose an option, the README's independent check).

    python benchmarks/bench_pretrained_quality.py [--ckpt CKPT] [--place-arms] [--refine 80] [--json out.json]
    python benchmarks/bench_pretrained_quality.py --unpaired ../shared/data/bvh/cmu
    python benchmarks/bench_pretrained_quality.py --targets ../shared/data/fbx/Clapping_Crowd.fbx
    python benchmarks/bench_pretrained_quality.py --performers ../shared/data/fbx/Clapping_Crowd.fbx \
        --clips ../shared/data/fbx/Clapping_Crowd.fbx --targets Mutant ../shared/data/gltf/Ely.glb
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("MESHRET_SHARED_DATA", ROOT.parent / "shared" / "data"))
CHARACTER_FILES = (".glb", ".gltf", ".npz", ".fbx")
MOTION_FILES = (".bvh", ".glb", ".gltf", ".fbx")


def torso_deviation(character, motion, copy) -> float:
    """Largest angle (degrees) over frames and torso joints between the output's and Copy's global rotations."""
    from meshret.kinematics import forward_kinematics
    from meshret.metrics.posture import torso_deviation as per_frame
    from meshret.rotations import rotation_6d_to_matrix
    from meshret.skeleton import CANONICAL_PARENTS

    off = character.skeleton.offsets
    ga, _ = forward_kinematics(rotation_6d_to_matrix(motion.rotations), motion.root, off, CANONICAL_PARENTS)
    gb, _ = forward_kinematics(rotation_6d_to_matrix(copy.rotations), copy.root, off, CANONICAL_PARENTS)
    return float(per_frame(ga, gb).max())


def pooled_checks(rows: list[dict], name: str) -> tuple[dict, dict]:
    """The bar on the held-out set as a whole (each pair weighted alike, as the paper's table pools its
    test set): the row's mean over pairs against Copy's. Returns ``(figures, checks)``."""
    mean = lambda row, key: sum(r[row][key] for r in rows) / len(rows)  # noqa: E731
    f = {k: mean(name, k) / max(mean("Copy", k), 1e-9) for k in ("penetration", "contact_error", "jitter")}
    f.update(kept=mean(name, "kept"), kept_copy=mean("Copy", "kept"), hand_cos=mean(name, "hand_cos"),
             hand_cos_copy=mean("Copy", "hand_cos"), torso_deg=max(r[name]["torso_deg"] for r in rows))
    checks = {"penetration": f["penetration"] <= 0.75, "contact_error": f["contact_error"] <= 0.7,
              "kept": f["kept"] >= f["kept_copy"], "jitter": f["jitter"] <= 1.05,
              "hand_cos": f["hand_cos"] >= f["hand_cos_copy"] - 0.01, "torso": f["torso_deg"] <= 10.0}
    return f, checks


def pooled_line(rows: list[dict], name: str) -> str:
    f, checks = pooled_checks(rows, name)
    return (f"{name}: pooled over the {len(rows)} pairs: penetration {f['penetration']:.2f}x, contact error "
            f"{f['contact_error']:.2f}x, kept {f['kept']:.3f} vs {f['kept_copy']:.3f}, jitter {f['jitter']:.3f}x, "
            f"hand cosine {f['hand_cos']:.3f} vs {f['hand_cos_copy']:.3f}, torso {f['torso_deg']:.1f} deg: "
            + ("PASS" if all(checks.values()) else "fail: " + ",".join(k for k, v in checks.items() if not v)))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", default="pretrained", help="checkpoint, or 'pretrained' for the bundled weights")
    p.add_argument("--targets", nargs="+", default=["Mutant", "Goblin_D_Shareyko"],
                   help="Mixamo character names (mixamo/characters/NAME.npz) or character files (.glb, .gltf, .npz, .fbx)")
    p.add_argument("--clips", nargs="+", default=["Angry", "Gangnam Style", "Salsa Dancing"],
                   help="Mixamo clip names (mixamo/motions/PERFORMER/NAME.bvh) or motion files (.bvh, .glb, .gltf, "
                        ".fbx) performed by each performer's rig")
    p.add_argument("--performers", nargs="+", default=["Mousey", "Sporty_Granny"],
                   help="Mixamo character names or character files (as --targets)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--max-frames", type=int, default=0, help="cut clips (30 fps frames; 0: whole clips)")
    p.add_argument("--place-arms", action="store_true",
                   help="also the rows model+place and Copy+place: the network's output and Copy's through "
                        "meshret.nets.arm_placement")
    p.add_argument("--refine", type=int, default=0,
                   help="also the row Copy+refine: Copy refined by meshret.refine for at most N steps (the teacher)")
    p.add_argument("--no-model", action="store_true", help="leave out the network's row (Copy+refine alone)")
    p.add_argument("--unpaired", metavar="DIR",
                   help="sources: the .bvh clips in DIR put on each performer (instead of --clips)")
    p.add_argument("--json", help="write the rows here")
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    mix = SHARED / "mixamo"
    if not mix.is_dir():
        print(f"needs {mix}", file=sys.stderr)
        return 2
    import meshret
    from meshret.evaluate import MetricGeometry, pose as _pose
    from meshret.metrics.jitter import jitter
    from meshret.metrics.posture import hand_direction_cosine
    from meshret.data.library import put_on_performer
    from meshret.io.rest_align import align_to_character
    from meshret.metrics import kept_contact_share
    from meshret.retarget import Retargeter

    model = None if args.no_model else (Retargeter.pretrained() if args.ckpt == "pretrained"
                                         else Retargeter.from_checkpoint(args.ckpt))
    copy = Retargeter.copy()
    # the network's own arm placement: its output stage, or the stage a network after the placement
    # (meshret.nets.after_stage) runs on Copy first; rows "network" (place_arms=False: no placement; for a
    # network after the placement, the network on Copy) and "Copy+stage" (Copy through that placement)
    net = model.task.net if model is not None else None
    stage_of = getattr(net, "placement_options", None)
    stage = (stage_of() if callable(stage_of) else None) or None
    if stage is None and callable(getattr(net, "input_placement_options", None)):
        stage = net.input_placement_options()
    own = (lambda: dict(stage)) if stage else None
    own_stage = bool(stage)
    geometry = MetricGeometry("paper")
    chars = {}

    def character(name):
        if name not in chars:
            as_file = Path(name)
            chars[name] = meshret.load_character(
                as_file if as_file.suffix in CHARACTER_FILES else mix / "characters" / f"{name}.npz")
        return chars[name]

    unpaired = sorted(Path(args.unpaired).glob("*.bvh")) if args.unpaired else None
    if args.unpaired and not unpaired:
        print(f"--unpaired {args.unpaired}: no .bvh clips there", file=sys.stderr)
        return 2
    rows = []
    for perf in args.performers:
        files = unpaired or [Path(clip) if Path(clip).suffix in MOTION_FILES else mix / "motions" / perf / f"{clip}.bvh"
                             for clip in args.clips]
        for f in files:
            if not f.exists():
                continue
            clip, src, plabel = f.stem, character(perf), Path(perf).stem
            if unpaired:  # scaled to the performer on the frames kept, as the bvh_clips dataset does
                m = put_on_performer(meshret.load_motion(f), src, max_frames=args.max_frames or None)
            else:
                m = align_to_character(meshret.load_motion(f), src).resample(30.0)
                if args.max_frames:
                    m = m.slice(0, args.max_frames)
            src_posed = _pose(src, m, geometry, 2)
            for tname in args.targets:
                tgt = character(tname)
                tlabel = Path(tname).stem
                out = {}
                out["Copy"] = copy.retarget(m, src, tgt)
                seconds = {}
                if not args.no_model:
                    t1 = time.perf_counter()
                    out["model"] = model.retarget(m, src, tgt)
                    seconds["model"] = time.perf_counter() - t1
                    if own_stage:  # the network without its output stage, and Copy through that stage
                        t1 = time.perf_counter()
                        out["network"] = model.retarget(m, src, tgt, place_arms=False)
                        seconds["network"] = time.perf_counter() - t1
                        t1 = time.perf_counter()
                        out["Copy+stage"] = copy.retarget(m, src, tgt, place_arms=own())
                        seconds["Copy+stage"] = time.perf_counter() - t1
                t2 = time.perf_counter()
                if args.place_arms and not args.no_model:
                    out["model+place"] = model.retarget(m, src, tgt, place_arms=True)
                    seconds["model+place"] = time.perf_counter() - t2
                if args.place_arms:
                    t3 = time.perf_counter()
                    out["Copy+place"] = copy.retarget(m, src, tgt, place_arms=True)
                    seconds["Copy+place"] = time.perf_counter() - t3
                if args.refine:
                    t4 = time.perf_counter()
                    out["Copy+refine"] = copy.retarget(m, src, tgt, refine=args.refine, progress=False)
                    seconds["Copy+refine"] = time.perf_counter() - t4
                    if args.place_arms:
                        t5 = time.perf_counter()
                        out["Copy+place+refine"] = copy.retarget(m, src, tgt, refine=args.refine, progress=False,
                                                                 place_arms=True)
                        seconds["Copy+place+refine"] = time.perf_counter() - t5
                row = {"performer": plabel, "clip": clip, "target": tlabel, "frames": m.num_frames, "seconds": seconds}
                for name, motion in out.items():
                    posed = _pose(tgt, motion, geometry, 2)
                    from meshret.metrics import contact_error

                    err, n = contact_error(src_posed.sensors, posed.sensors, geometry.hand_sensors,
                                           geometry.body_sensors, src_posed.valid, posed.valid,
                                           float(src.arm_radius), float(tgt.arm_radius))
                    kept, _ = kept_contact_share(src_posed.sensors, posed.sensors, geometry.hand_sensors,
                                              geometry.body_sensors, src_posed.valid, posed.valid,
                                              float(src.arm_radius), float(tgt.arm_radius))
                    row[name] = {"penetration": 100 * float(posed.penetration.mean()), "contact_error": float(err),
                                 "kept": float(kept), "jitter": float(jitter(posed.joints, float(tgt.height))),
                                 "hand_cos": float(hand_direction_cosine(src_posed.joints, posed.joints)),
                                 "torso_deg": torso_deviation(tgt, motion, out["Copy"])}
                c = row["Copy"]
                row["pass"] = {}
                for name in seconds:
                    o = row[name]
                    checks = {"penetration": o["penetration"] <= 0.75 * c["penetration"],
                              "contact_error": o["contact_error"] <= 0.7 * c["contact_error"],
                              "kept": o["kept"] >= c["kept"], "jitter": o["jitter"] <= 1.05 * c["jitter"],
                              "hand_cos": o["hand_cos"] >= c["hand_cos"] - 0.01, "torso": o["torso_deg"] <= 10.0}
                    row["pass"][name] = checks
                    print(f"{plabel:>13} {clip:>14} -> {tlabel:<18} {name:<11} pen {c['penetration']:5.1f} -> "
                          f"{o['penetration']:5.1f} % ({o['penetration'] / max(c['penetration'], 1e-9):.2f}x)  cerr "
                          f"{c['contact_error']:.3f} -> {o['contact_error']:.3f} "
                          f"({o['contact_error'] / max(c['contact_error'], 1e-9):.2f}x)  kept {c['kept']:.2f} -> "
                          f"{o['kept']:.2f}  jit {o['jitter'] / max(c['jitter'], 1e-9):.2f}x  cos {c['hand_cos']:.3f} -> "
                          f"{o['hand_cos']:.3f}  torso {o['torso_deg']:.1f} deg  {m.num_frames / seconds[name]:.0f} fr/s  "
                          f"{'PASS' if all(checks.values()) else 'fail: ' + ','.join(k for k, v in checks.items() if not v)}",
                          flush=True)
                rows.append(row)
    for name in (rows[0]["pass"] if rows else []):
        med = lambda key: sorted(x[name][key] / max(x["Copy"][key], 1e-9) for x in rows)[len(rows) // 2]  # noqa: E731
        print(f"{name}: median ratios to Copy: penetration {med('penetration'):.2f}x, contact error "
              f"{med('contact_error'):.2f}x, jitter {med('jitter'):.2f}x; pairs passing all: "
              f"{sum(all(r['pass'][name].values()) for r in rows)}/{len(rows)}")
    for name in (rows[0]["pass"] if rows else []):
        print(pooled_line(rows, name))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
