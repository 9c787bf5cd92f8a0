"""``meshret view --motion CLIP --source A --target B [--ckpt CKPT|none] [--refine N]`` or ``meshret view RESULT.glb
[--source-motion CLIP [--source A]]``: the clip and its retargeting side by side in the browser (the ``view`` extra).

Serves on ``--host`` (127.0.0.1: this machine only) and ``--port``, prints the URL and runs until
Ctrl-C. ``--screenshot PNG`` instead loads the page in headless Chromium, writes a screenshot and exits.
"""

from __future__ import annotations

import time

from ..errors import MeshretError


def add_arguments(p) -> None:
    p.add_argument("result", nargs="?", help="a retargeted .glb (mesh + animation) to look at, instead of --motion")
    p.add_argument("--motion", help="the source clip (.bvh, .glb/.gltf, .fbx)")
    p.add_argument("--source", help="the source character (default: the motion file's own mesh, when it has one)")
    p.add_argument("--target", help="the target character (.npz, .glb/.gltf, .fbx)")
    p.add_argument("--source-motion", help="with RESULT.glb: the source clip it was retargeted from")
    p.add_argument("--ckpt", default="none", help="a checkpoint from meshret fit, or 'none' (Copy; default)")
    p.add_argument("--refine", type=int, default=0, metavar="N", help="test-time refinement steps (default 0)")
    p.add_argument("--no-copy", action="store_true", help="do not show Copy beside the result")
    p.add_argument("--mapping", help="joint mapping file for the motion's rig")
    p.add_argument("--animation", help="animation name or index (glTF/FBX motions)")
    p.add_argument("--max-frames", type=int, default=None, metavar="N", help="at most N frames, evenly spread")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, default=8080, help="port (default 8080; the next free one if taken)")
    p.add_argument("--play", action="store_true", help="start playing")
    p.add_argument("--screenshot", metavar="PNG", help="take a headless-Chromium screenshot of the page and exit")
    p.add_argument("--frame", type=int, default=0, help="with --screenshot: scrub to this frame first")


def run(args) -> int:
    from ..view import prepare, prepare_result, require_viser

    require_viser()
    if args.refine < 0:
        raise MeshretError(f"--refine: steps must be >= 0, got {args.refine}")
    if args.result:
        if args.motion:
            raise MeshretError("meshret view: give either RESULT.glb or --motion, not both")
        scene = prepare_result(args.result, args.source_motion, args.source, mapping=args.mapping,
                               animation=args.animation, max_frames=args.max_frames)
    else:
        if not args.motion or not args.target:
            raise MeshretError("meshret view: give RESULT.glb, or --motion CLIP and --target B (and --source A "
                               "for a BVH clip)")
        scene = prepare(args.motion, args.source, args.target, ckpt=args.ckpt, refine=args.refine,
                        copy=not args.no_copy, mapping=args.mapping, animation=args.animation,
                        max_frames=args.max_frames, progress=bool(args.refine))
    from ..view.server import Viewer

    viewer = Viewer(scene, host=args.host, port=args.port, play=args.play)
    print(f"meshret view: {scene.title}, {scene.num_frames} frames at {scene.fps:g} fps; open {viewer.url}",
          flush=True)
    try:
        if args.screenshot:
            from ..view.browser import screenshot_viewer

            screenshot_viewer(viewer.url, args.screenshot, frame=args.frame, viewer=viewer)
            print(f"wrote {args.screenshot}")
            return 0
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        return 0
    finally:
        viewer.stop()
