"""``meshret inspect PATH``: format, mesh size, height, joints and their canonical mapping, animations."""

from __future__ import annotations

from pathlib import Path

from ..errors import FileFormatError, JointMappingError


def add_arguments(p) -> None:
    p.add_argument("path", help="a .npz, .glb/.gltf, .bvh or .fbx file")
    p.add_argument("--joint-map", "--mapping", dest="mapping", metavar="FILE",
                   help="joint mapping file (JSON/YAML {their_name: canonical_name}) for joints not named by a known scheme")
    p.add_argument("--character", help="for a motion: its performing character; prints the source diagnosis "
                                       "(arm penetration per frame)")
    p.add_argument("--json", help="write the diagnosis (summary and per-frame curve) to this JSON file")
    p.add_argument("--plot", metavar="PNG", help="with --character: draw the per-frame penetration curve to this PNG")
    p.add_argument("--step", type=int, default=2, help="diagnose every N-th frame (default 2)")
    p.add_argument("--sensors", help="for a character: render its sensors (valid/invalid) to this PNG")
    p.add_argument("--motion", help="with --sensors: also draw the DMI pairs of one observer at --frame of this clip")
    p.add_argument("--frame", type=int, default=0, help="with --sensors --motion: the frame to draw")


def _mapping_lines(jmap) -> list[str]:
    lines = [f"joint mapping ({jmap.scheme} names, {len(jmap.rig_names)} joints in the file):"]
    for canon, rig in jmap.describe():
        lines.append(f"  {canon:<14} <- {rig}")
    if jmap.synthesised:
        lines.append(f"  synthesised (identity rotation): {', '.join(jmap.synthesised)}")
    folded = list(jmap.folded.items())
    if folded:
        lines.append(f"  {len(folded)} other joints fold into their nearest mapped ancestor: "
                     + ", ".join(f"{n} -> {c}" for n, c in folded[:12]) + (" ..." if len(folded) > 12 else ""))
    return lines


def describe(path, mapping=None) -> str:
    """A human-readable description of a supported file."""
    from .. import io
    from ..io.arm_rest import arm_rest_line
    from ..io.rig import facing_line

    path = Path(path)
    ext = path.suffix.lower()
    if not path.exists():
        raise FileFormatError(path, "no such file")
    fmt = {".npz": "R2ET character (npz)", ".glb": "glTF binary (glb)", ".gltf": "glTF (gltf)", ".bvh": "BVH motion",
           ".fbx": "FBX"}.get(ext)
    if fmt is None:
        raise FileFormatError(path, f"unsupported extension {ext!r}")
    out = [f"{path}", f"format: {fmt}"]
    if ext in io.CHARACTER_FORMATS:
        try:
            ch = io.load_character(path, mapping=mapping)
        except FileFormatError as exc:
            if ext == ".npz":
                raise
            out.append(f"character: none ({exc.problem})")
        except JointMappingError as exc:
            out.append(f"character: cannot map: {exc}")
        else:
            out.append(f"vertices: {ch.num_vertices}, faces: {int(ch.faces.shape[0])}")
            out.append(f"height: {ch.height:.1f} cm, arm radius: {ch.arm_radius:.2f} cm")
            if ch.joint_map is not None and ch.rig is not None:
                out.append(facing_line(ch.rig, ch.joint_map))
                out.append(arm_rest_line(ch.rig))
            if ch.joint_map is not None:
                out += _mapping_lines(ch.joint_map)
    if ext in (".glb", ".gltf"):
        from .gltf_anims import animation_lines

        out += animation_lines(path)
    if ext in (".bvh", ".fbx"):
        try:
            motion = io.load_motion(path, mapping=mapping)
        except FileFormatError as exc:
            if ext == ".bvh":
                raise
            out.append(f"animation: none ({exc.problem})")
        else:
            out.append(f"animation: {motion.name}: {motion.num_frames} frames at {motion.fps:g} fps "
                       f"({motion.duration:.2f} s)")
            jmap = getattr(motion, "joint_map", None)
            if jmap is not None and ext == ".bvh":
                if getattr(motion, "rig", None) is not None:
                    out.append(facing_line(motion.rig, jmap))
                    out.append(arm_rest_line(motion.rig))
                out += _mapping_lines(jmap)
    return "\n".join(out)


def run(args) -> int:
    if args.plot and not args.character:
        from ..errors import MeshretError

        raise MeshretError("--plot draws the source diagnosis: give the clip's performer with --character")
    print(describe(args.path, mapping=args.mapping))
    if args.sensors:
        from .. import io
        from ..sensors import extract_sensors
        from ..render.sensors import render_sensors

        ch = io.load_character(args.path, mapping=args.mapping)
        motion = io.load_motion(args.motion) if args.motion else None
        render_sensors(ch, extract_sensors(ch), args.sensors, motion=motion, frame=args.frame)
        print(f"wrote {args.sensors}")
    if args.character:
        import json

        from .. import io
        from ..diagnosis import diagnose

        ch = io.load_character(args.character)
        motion = io.load_motion(args.path, mapping=args.mapping)
        print(f"diagnosing {len(range(0, motion.num_frames, args.step))} frames of {motion.name} on {ch.name} ...",
              flush=True)
        diag = diagnose(ch, motion, step=args.step)
        s = diag.summary()
        print(f"source diagnosis on {ch.name} ({s['frames_evaluated']} frames): arm vertices inside the body "
              f"{100 * s['mean_ratio']:.1f} % on average, {100 * s['max_ratio']:.1f} % at worst, "
              f"{100 * s['frames_over_1pct']:.0f} % of frames above 1 %, deepest {s['max_depth_cm']:.1f} cm; "
              + ("PENETRATING source (use a clean-target recipe or --refine)" if s["penetrating"] else "clean source"))
        if args.json:
            from ..atomic import atomic_write_text

            atomic_write_text(args.json, json.dumps(diag.to_dict()))
            print(f"wrote {args.json}")
        if args.plot:
            from ..render.plots import plot_diagnosis

            plot_diagnosis(diag, args.plot, title=f"{motion.name} on {ch.name}: arm vertices inside the body")
            print(f"wrote {args.plot}")
    return 0
