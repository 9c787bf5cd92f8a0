"""Readers and writers; :func:`load_character` and :func:`load_motion` choose the reader by extension."""

from __future__ import annotations

from pathlib import Path

from ..errors import FileFormatError

CHARACTER_FORMATS = (".npz", ".glb", ".gltf", ".fbx")
MOTION_FORMATS = (".bvh", ".glb", ".gltf", ".fbx")


def _check(path, formats, what):
    path = Path(path)
    if not path.exists():
        raise FileFormatError(path, f"no such file (expected a {what} file: {', '.join(formats)})")
    ext = path.suffix.lower()
    if ext not in formats:
        raise FileFormatError(path, f"unsupported extension {ext!r} for a {what}; supported: {', '.join(formats)}")
    return path, ext


def load_character(path, mapping=None, **kwargs):
    """Load a skinned character mapped to the canonical skeleton.

    Args:
        path: ``.npz`` (R2ET), ``.glb``/``.gltf`` or ``.fbx`` (needs the ``fbx`` extra).
        mapping: optional ``{canonical: rig_name}`` dict or mapping-file path.
    """
    path, ext = _check(path, CHARACTER_FORMATS, "character")
    if ext == ".npz":
        from .npz import read_npz_character

        return read_npz_character(path, mapping=mapping)
    if ext in (".glb", ".gltf"):
        from .gltf import read_gltf_character

        return read_gltf_character(path, mapping=mapping, **kwargs)
    from .fbx import read_fbx_character

    return read_fbx_character(path, mapping=mapping, **kwargs)


def load_motion(path, character=None, mapping=None, fps=None, animation=None, **kwargs):
    """Load a motion on the canonical skeleton.

    Args:
        path: ``.bvh``, ``.glb``/``.gltf`` (an animation) or ``.fbx``.
        character: unused by BVH; for glTF a character whose rig the animation drives may be given.
        mapping: optional joint mapping (dict or file).
        fps: resample to this frame rate (glTF animations are sampled at it; default 30 for glTF,
            the file's own rate for BVH).
        animation: glTF/FBX animation name or index (default: the first).
    """
    path, ext = _check(path, MOTION_FORMATS, "motion")
    if ext == ".bvh":
        from .bvh import read_bvh_motion

        motion = read_bvh_motion(path, mapping=mapping)
        return motion.resample(fps) if fps else motion
    if ext in (".glb", ".gltf"):
        from .gltf import read_gltf_motion

        return read_gltf_motion(path, mapping=mapping, fps=fps or 30.0, animation=animation)
    from .fbx import read_fbx_motion

    return read_fbx_motion(path, mapping=mapping, fps=fps, animation=animation)
