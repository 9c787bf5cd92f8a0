"""Helpers shared by the commands that take a clip, its performer and a target (retarget, render)."""

from __future__ import annotations

from pathlib import Path

from ..errors import MeshretError


def load_clip_and_characters(motion_path, source_path=None, target_path=None, mapping=None, animation=None):
    """(motion, source, target): the source defaults to the motion file's own mesh when it has one."""
    from .. import io

    motion = io.load_motion(motion_path, mapping=mapping, animation=animation)
    if source_path:
        source = io.load_character(source_path)
    elif Path(motion_path).suffix.lower() in (".glb", ".gltf", ".fbx"):
        source = io.load_character(motion_path)
    else:
        raise MeshretError(f"{motion_path}: a BVH file carries no mesh; give the performing character with --source")
    target = io.load_character(target_path) if target_path else None
    return motion, source, target
