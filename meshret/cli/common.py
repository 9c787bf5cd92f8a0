"""Helpers shared by the commands that take a clip, its performer and a target (retarget, render)."""

from __future__ import annotations

from pathlib import Path

from ..errors import FileFormatError, InvalidValueError, MeshretError


def check_output(path, extensions=(".bvh", ".glb")) -> Path:
    """Fail before any work when ``path`` cannot be written: its extension, a missing or read-only folder."""
    import tempfile

    path = Path(path)
    if extensions and path.suffix.lower() not in extensions:
        raise FileFormatError(path, f"unsupported output extension {path.suffix!r}; use {' or '.join(extensions)}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise FileFormatError(path, f"the output folder {str(folder)!r} does not exist; create it first")
    try:  # a probe file says more than os.access (root, read-only mounts, ACLs)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise FileFormatError(path, f"the output folder {str(folder)!r} cannot be written ({exc.strerror})") from None
    return path


def check_steps(option: str, value) -> int:
    """A step count given on the command line: an integer >= 0."""
    if value is not None and int(value) < 0:
        raise InvalidValueError(f"{option}: expected a number of steps >= 0, got {value}")
    return value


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
