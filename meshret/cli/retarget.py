"""``meshret retarget --ckpt CKPT --motion CLIP --source A --target B --out OUT [--refine N]``."""

from __future__ import annotations

import time
from pathlib import Path

from ..errors import FileFormatError


#: At most this many whole-clip steps for ``--refine`` without a number (it stops on convergence, see meshret.refine).
DEFAULT_REFINE_STEPS = 80


def add_arguments(p) -> None:
    p.add_argument("--ckpt", required=True, help="a checkpoint from meshret fit, or 'none' for optimisation only")
    p.add_argument("--motion", required=True, help="the source clip (.bvh, .glb/.gltf, .fbx)")
    p.add_argument("--source", help="the source character (default: the motion file's own mesh, when it has one)")
    p.add_argument("--target", required=True, help="the target character (.npz, .glb/.gltf, .fbx)")
    p.add_argument("--out", required=True, nargs="+", help="output file(s): .bvh and/or .glb (by extension)")
    p.add_argument("--refine", type=int, nargs="?", const=DEFAULT_REFINE_STEPS, default=None, metavar="N",
                   help=f"test-time optimisation steps (--refine alone: {DEFAULT_REFINE_STEPS}; default 0 with a "
                        f"checkpoint, {DEFAULT_REFINE_STEPS} with --ckpt none); it cleans the source's "
                        "interpenetration and pushes the arms out of the target's body (meshret.refine)")
    p.add_argument("--mapping", help="joint mapping file for the motion's rig")
    p.add_argument("--animation", help="animation name or index (glTF/FBX motions)")


def run(args) -> int:
    from ..retarget import Retargeter, write_motion
    from .common import load_clip_and_characters

    outs = [Path(o) for o in args.out]
    for o in outs:  # fail before any work, and never leave a partial file
        if o.suffix.lower() not in (".bvh", ".glb"):
            raise FileFormatError(o, "unsupported output extension; use .bvh or .glb")
        if not o.parent.exists():
            raise FileFormatError(o, f"the output folder {o.parent} does not exist")
    motion, source, target = load_clip_and_characters(args.motion, args.source, args.target, args.mapping,
                                                      args.animation)
    if args.ckpt.lower() == "none":
        retargeter = Retargeter.copy()
        refine = DEFAULT_REFINE_STEPS if args.refine is None else args.refine
    else:
        retargeter = Retargeter.from_checkpoint(args.ckpt)
        refine = args.refine or 0
    t0 = time.time()
    out = retargeter.retarget(motion, source, target, refine=refine, progress=True)
    for o in outs:
        write_motion(o, out, target)
        print(f"wrote {o} ({out.num_frames} frames at {out.fps:g} fps on {target.name})")
    print(f"retargeted {motion.name} from {source.name} to {target.name} in {time.time() - t0:.1f} s"
          + (f" with {refine} refinement steps" if refine else ""))
    return 0
