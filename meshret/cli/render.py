"""``meshret render``: a side-by-side video and/or a contact sheet of a source clip and its retargeting.

    meshret render --motion CLIP --source A --target B --out out.gif            # Copy (no checkpoint)
    meshret render --motion CLIP --source A --target B --ckpt run/last.ckpt --refine 50 --out out.mp4
    meshret render --motion CLIP --source A --target B --retargeted out.bvh --sheet sheet.png

The retargeted clip comes from ``--retargeted`` (a BVH or GLB written on the target, e.g. by
``meshret retarget``), or is computed here with ``--ckpt`` (``none``, the default, is Copy: the
source's rotations on the target; ``--refine N`` adds N test-time optimisation steps). Headless:
matplotlib Agg on the CPU, no display or GPU. Output paths are checked before any work.
"""

from __future__ import annotations

import time
from pathlib import Path

from ..errors import MeshretError


def add_arguments(p) -> None:
    p.add_argument("--motion", required=True, help="the source clip (.bvh, .glb/.gltf, .fbx)")
    p.add_argument("--source", help="the source character (default: the motion file's own mesh, when it has one)")
    p.add_argument("--target", required=True, help="the target character (.npz, .glb/.gltf, .fbx)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--retargeted",
                   help="the retargeted clip on the target (.bvh or .glb), instead of retargeting here")
    g.add_argument("--ckpt", default="none",
                   help="checkpoint to retarget with, 'pretrained' for the bundled network, or 'none' for Copy "
                        "(default: none)")
    p.add_argument("--refine", type=int, default=0,
                   help="test-time optimisation steps when retargeting here (default 0: none)")
    p.add_argument("--out", help="the video: .gif, or .mp4 (needs imageio-ffmpeg; else a GIF is written)")
    p.add_argument("--sheet", help="a contact sheet .png (source row over target row)")
    p.add_argument("--beside-copy", action="store_true",
                   help="the sheet gets a Copy row (the source's rotations on the target) above the retargeting")
    p.add_argument("--frames", help="clip frames: START:STOP[:STEP], I,J,K or a count N (default: all, "
                                    "subsampled to --max-frames for the video, picked by contact for the sheet)")
    p.add_argument("--max-frames", type=int, default=60, help="at most this many video frames (default 60)")
    p.add_argument("--fps", type=float, default=None, help="video playback rate (default 12)")
    p.add_argument("--sheet-frames", type=int, default=6, help="frames on the contact sheet (default 6)")
    p.add_argument("--pick", choices=("contact", "lost", "uniform"), default="contact",
                   help="how the sheet picks frames without --frames (default: most hand-body contacts)")
    p.add_argument("--no-highlight", action="store_true", help="plain meshes: no penetration / contact highlights")
    p.add_argument("--title", help="a title line on the contact sheet")
    p.add_argument("--joint-map", "--mapping", dest="mapping", metavar="FILE",
                   help="joint mapping file for the motion's rig (JSON/YAML {their_name: canonical_name})")
    p.add_argument("--animation", help="animation name or index (glTF/FBX motions)")


def run(args) -> int:
    import torch

    from .. import io
    from ..render.frames import parse_frames
    from ..render.video import VIDEO_FORMATS, check_output
    from .common import check_steps, load_clip_and_characters

    check_steps("--refine", args.refine)

    if args.beside_copy and not args.sheet:
        raise MeshretError("--beside-copy: draws a row on the contact sheet; give --sheet PNG")
    if not args.out and not args.sheet:
        raise MeshretError("nothing to write: give --out VIDEO (.gif/.mp4) and/or --sheet PNG")
    out = check_output(args.out, VIDEO_FORMATS) if args.out else None  # fail before any work
    sheet = check_output(args.sheet, (".png",)) if args.sheet else None
    frames = parse_frames(args.frames)
    torch.set_num_threads(1)  # many small tensor ops: one thread is fastest, and leaves the other core free

    t0 = time.time()
    motion, source, target = load_clip_and_characters(args.motion, args.source, args.target, args.mapping,
                                                      args.animation)
    if args.retargeted:
        retargeted = io.load_motion(args.retargeted)
        how = Path(args.retargeted).name
    else:
        from ..retarget import Retargeter

        if args.ckpt.lower() == "none":
            retargeter, how = Retargeter.copy(), "Copy"
        elif args.ckpt == "pretrained":
            retargeter, how = Retargeter.pretrained(), "bundled network"
        else:
            retargeter, how = Retargeter.from_checkpoint(args.ckpt), Path(args.ckpt).stem
        if args.refine:
            how += f" + {args.refine} refine"
        retargeted = retargeter.retarget(motion, source, target, refine=args.refine, progress=args.refine > 0)
    if retargeted.num_frames != motion.num_frames and abs(retargeted.fps - motion.fps) < 1e-3:
        print(f"note: {motion.num_frames} source frames, {retargeted.num_frames} retargeted; using the first "
              f"{min(motion.num_frames, retargeted.num_frames)}")
    labels = (f"{source.name} (source)", f"{target.name} ({how})")
    highlight = not args.no_highlight
    print(f"loaded {motion.name} ({motion.num_frames} frames at {motion.fps:g} fps): {source.name} -> {target.name} "
          f"({how}) in {time.time() - t0:.1f} s")
    if out is not None:
        import warnings

        from ..render.video import render_comparison

        stats: dict = {}
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            path = render_comparison(source, motion, target, retargeted, out, frames=frames, fps=args.fps,
                                     highlight=highlight, max_frames=args.max_frames, labels=labels, stats=stats)
        for w in caught:
            print(f"warning: {w.message}")
        print(f"wrote {path} ({stats['frames']} frames, {stats['render_ms_per_frame']:.0f} ms per frame, "
              f"highlights {stats['prepare_s']:.1f} s)")
    if sheet is not None:
        from ..render.sheet import render_contact_sheet

        stats = {}
        copy = None
        if args.beside_copy:
            from ..retarget import Retargeter

            copy = Retargeter.copy().retarget(motion, source, target)
        path = render_contact_sheet(source, motion, target, retargeted, sheet, frames=frames,
                                    n=args.sheet_frames, highlight=highlight, pick=args.pick, labels=labels,
                                    title=args.title, stats=stats, copy_motion=copy)
        print(f"wrote {path} ({stats['frames']} frames, {stats['size'][1]}x{stats['size'][0]} px)")
    return 0
