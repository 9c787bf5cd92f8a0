"""FBX through Blender's ``bpy`` module (the optional ``fbx`` extra), run in a subprocess.

No well-kept pure-Python FBX reader handles skins and animation; Blender's importer does. We run
Blender's importer in a subprocess (bpy is large and not fork-safe, and a crash there must not take
the caller down), export the scene as a GLB with Blender's glTF exporter, and read that GLB with
:mod:`meshret.io.gltf`. Conversions are cached by the FBX file's content hash.

The Python that has ``bpy`` is, in order: ``$MESHRET_BPY_PYTHON``, or the current interpreter when
``import bpy`` works there (``pip install "meshret[fbx]"``). Without one, reading an FBX raises
:class:`~meshret.errors.OptionalDependencyError` with the install hint.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

from ..errors import FileFormatError, OptionalDependencyError

_SCRIPT = r"""
import sys
import bpy
src, dst = sys.argv[-2], sys.argv[-1]
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.fbx(filepath=src, automatic_bone_orientation=False)
if not any(o.type == "ARMATURE" for o in bpy.data.objects) and not any(o.type == "MESH" for o in bpy.data.objects):
    sys.exit(3)
bpy.ops.export_scene.gltf(filepath=dst, export_format="GLB", export_animations=True, export_skins=True,
                          export_yup=True, export_apply=False)
"""


def bpy_python() -> str | None:
    """Path of a Python interpreter that can ``import bpy``, or None."""
    env = os.environ.get("MESHRET_BPY_PYTHON")
    if env:
        return env
    if importlib.util.find_spec("bpy") is not None:
        return sys.executable
    return None


def fbx_available() -> bool:
    return bpy_python() is not None


def _cache_dir() -> Path:
    root = Path(os.environ.get("MESHRET_CACHE", Path.home() / ".cache" / "meshret"))
    d = root / "fbx"
    d.mkdir(parents=True, exist_ok=True)
    return d


def fbx_to_glb(path) -> Path:
    """Convert an FBX file to a cached GLB with Blender; returns the GLB path."""
    path = Path(path)
    python = bpy_python()
    if python is None:
        raise OptionalDependencyError(
            f"{path}: reading FBX needs Blender's bpy module: pip install 'meshret[fbx]' "
            "(or set MESHRET_BPY_PYTHON to a Python that has bpy)")
    digest = hashlib.sha1(path.read_bytes()).hexdigest()[:16]
    out = _cache_dir() / f"{path.stem}-{digest}.glb"
    if out.exists():
        return out
    with tempfile.TemporaryDirectory() as tmp:
        tmp_glb = Path(tmp) / "scene.glb"
        proc = subprocess.run([python, "-c", _SCRIPT, str(path.resolve()), str(tmp_glb)], capture_output=True,
                              text=True, timeout=600)
        if proc.returncode != 0 or not tmp_glb.exists():
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
            raise FileFormatError(path, f"Blender could not import this FBX (exit {proc.returncode}): {' | '.join(tail)}")
        os.replace(tmp_glb, out)
    return out


@contextlib.contextmanager
def _warnings_naming(fbx: Path, glb: Path):
    """Re-issue the glTF reader's warnings about the cached GLB under the FBX's own path."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield
    for w in caught:
        warnings.warn(str(w.message).replace(str(glb), str(fbx)), w.category, stacklevel=4)


def read_fbx_character(path, mapping=None, **kwargs):
    """A skinned character from an FBX file (through Blender and the glTF reader)."""
    from .gltf import read_gltf_character

    glb = fbx_to_glb(path)
    try:
        with _warnings_naming(Path(path), glb):
            ch = read_gltf_character(glb, mapping=mapping, **kwargs)
    except FileFormatError as exc:
        raise FileFormatError(path, exc.problem) from None
    ch.source = str(path)
    ch.name = Path(path).stem
    return ch


def read_fbx_motion(path, mapping=None, fps=None, animation=None):
    """The animation of an FBX file, sampled at ``fps`` (default 30)."""
    from .gltf import read_gltf_motion

    glb = fbx_to_glb(path)
    try:
        with _warnings_naming(Path(path), glb):
            motion = read_gltf_motion(glb, mapping=mapping, fps=fps or 30.0, animation=animation)
    except FileFormatError as exc:
        raise FileFormatError(path, exc.problem) from None
    motion.source = str(path)
    return motion
