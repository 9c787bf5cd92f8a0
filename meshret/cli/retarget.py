"""``meshret retarget [--ckpt CKPT|pretrained|none] --motion CLIP --source A --target B --out OUT [--refine N]``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path


#: At most this many whole-clip steps for ``--refine`` without a number (it stops on convergence, see meshret.refine).
DEFAULT_REFINE_STEPS = 80


def add_arguments(p) -> None:
    p.add_argument("--ckpt", default="pretrained",
                   help="a checkpoint from meshret fit; 'pretrained' (default) for the bundled network; 'none' for "
                        "Copy plus optimisation only")
    p.add_argument("--motion", required=True, help="the source clip (.bvh, .glb/.gltf, .fbx)")
    p.add_argument("--source", help="the source character (default: the motion file's own mesh, when it has one)")
    p.add_argument("--target", required=True, help="the target character (.npz, .glb/.gltf, .fbx)")
    p.add_argument("--out", required=True, nargs="+", help="output file(s): .bvh and/or .glb (by extension)")
    p.add_argument("--refine", type=int, nargs="?", const=DEFAULT_REFINE_STEPS, default=None, metavar="N",
                   help=f"test-time optimisation steps (--refine alone: {DEFAULT_REFINE_STEPS}; default 0 with a "
                        f"checkpoint, {DEFAULT_REFINE_STEPS} with --ckpt none); it cleans the source's "
                        "interpenetration and pushes the arms out of the target's body (meshret.refine)")
    p.add_argument("--place-arms", action=argparse.BooleanOptionalAction, default=None,
                   help="put the hands on the source's contacts and the arms out of the target's body after the "
                        "network (an analytic stage, meshret.nets.arm_placement). Default: the network's own output "
                        "stage (the bundled network has one); --no-place-arms: the bare network")
    p.add_argument("--joint-map", "--mapping", dest="mapping", metavar="FILE",
                   help="joint mapping file for the motion's rig (JSON/YAML {their_name: canonical_name})")
    p.add_argument("--animation", help="animation name or index (glTF/FBX motions)")


def run(args) -> int:
    from .common import check_output, check_steps, load_clip_and_characters

    t0 = time.time()
    check_steps("--refine", args.refine)
    outs = [check_output(o) for o in args.out]  # fail before any work, and never leave a partial file
    from ..retarget import Retargeter, write_motion

    if args.ckpt.lower() == "none":  # the checkpoint first: a bad one fails before the clip is read
        retargeter, how = Retargeter.copy(), "Copy"
        refine = DEFAULT_REFINE_STEPS if args.refine is None else args.refine
    else:
        if args.ckpt == "pretrained":
            retargeter, how = Retargeter.pretrained(), "the bundled network"
        else:
            retargeter, how = Retargeter.from_checkpoint(args.ckpt), Path(args.ckpt).name
        refine = args.refine or 0
    if args.place_arms:
        how += " + arm placement"
    elif args.place_arms is False:
        how += ", no arm placement"
    motion, source, target = load_clip_and_characters(args.motion, args.source, args.target, args.mapping,
                                                      args.animation)
    print(f"loaded {motion.name} ({motion.num_frames} frames at {motion.fps:g} fps), {source.name} -> {target.name} "
          f"in {time.time() - t0:.1f} s; retargeting with {how}" + (f" + {refine} refinement steps" if refine else ""),
          flush=True)
    out = retargeter.retarget(motion, source, target, refine=refine, progress=True, place_arms=args.place_arms)
    for o in outs:
        write_motion(o, out, target)
        print(f"wrote {o} ({out.num_frames} frames at {out.fps:g} fps on {target.name})", flush=True)
    print(f"retargeted {motion.name} from {source.name} to {target.name} with {how}"
          + (f" + {refine} refinement steps" if refine else "") + f" in {time.time() - t0:.1f} s end to end")
    return 0
