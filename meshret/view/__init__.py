"""``meshret view``: a clip, its retargeting and Copy side by side in the browser (the ``view`` extra, viser).

- :mod:`meshret.view.scene` poses everything and computes the highlights (plain arrays, no viser);
- :mod:`meshret.view.server` shows a scene with viser (:class:`~meshret.view.server.Viewer`);
- :func:`view` (also ``meshret.view(...)``) loads, retargets, builds and serves in one call and
  returns the running :class:`Viewer` (it does not block: made for notebooks; ``viewer.stop()``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from ..errors import MeshretError, OptionalDependencyError
from .scene import ViewBody, ViewScene, build_result_scene, build_scene

__all__ = ["ViewBody", "ViewScene", "build_scene", "build_result_scene", "prepare", "prepare_result", "view",
           "require_viser"]


def require_viser():
    """Import viser, or fail with the install line."""
    try:
        import viser  # noqa: F401
    except ImportError:
        raise OptionalDependencyError("meshret view needs the 'view' extra: pip install 'meshret[view]' (viser)") from None
    return viser


def _character(c):
    from .. import io

    return io.load_character(c) if isinstance(c, (str, Path)) else c


def _clip_and_source(motion_path, source, mapping, animation):
    """(motion, source character): the source defaults to the motion file's own mesh (glTF, FBX)."""
    from .. import io

    motion = io.load_motion(motion_path, mapping=mapping, animation=animation)
    if source is None:
        if Path(motion_path).suffix.lower() not in (".glb", ".gltf", ".fbx"):
            raise MeshretError(f"{motion_path}: a BVH file carries no mesh; give the performing character with "
                               "--source")
        source = motion_path
    return motion, _character(source)


def prepare(motion, source=None, target=None, *, ckpt=None, refine: int = 0, copy: bool = True, mapping=None,
            animation=None, max_frames: int | None = None, progress: bool = False) -> ViewScene:
    """Retarget ``motion`` from ``source`` onto ``target`` and build the scene.

    Args:
        motion: a clip path (.bvh, .glb/.gltf, .fbx) or a :class:`meshret.Motion`.
        source, target: character paths or :class:`meshret.Character` (the source defaults to the
            motion file's own mesh).
        ckpt: a checkpoint path or a :class:`meshret.Retargeter`; ``None``/``'none'``: Copy (with ``refine``).
        refine: test-time refinement steps.
        copy: also show Copy beside the result.
        max_frames: at most this many frames, evenly spread (``None``: all).
    """
    from ..retarget import Retargeter

    if isinstance(motion, (str, Path)):
        motion, source = _clip_and_source(motion, source, mapping, animation)
    source, target = _character(source), _character(target)
    if source is None or target is None:
        raise MeshretError("meshret view: give the source and the target character")
    if ckpt is None or (isinstance(ckpt, str) and ckpt.lower() == "none"):
        retargeter = Retargeter.copy()
    elif isinstance(ckpt, Retargeter):
        retargeter = ckpt
    else:
        retargeter = Retargeter.from_checkpoint(ckpt)
    result = retargeter.retarget(motion, source, target, refine=int(refine or 0), progress=progress)
    copy_motion = None
    if copy and (retargeter.task is not None or refine):
        copy_motion = Retargeter.copy().retarget(motion, source, target)
    label = "Copy" if retargeter.task is None and not refine else (
        "result" + (f", refine {refine}" if refine else ""))
    return build_scene(source, motion, target, result, copy_motion, labels=("source", label),
                       max_frames=max_frames)


def prepare_result(result, source_motion=None, source=None, *, mapping=None, animation=None,
                   max_frames: int | None = None) -> ViewScene:
    """A retargeted GLB (mesh + animation), optionally beside the source clip it came from."""
    from .. import io

    result = Path(result)
    if result.suffix.lower() not in (".glb", ".gltf"):
        raise MeshretError(f"{result}: meshret view RESULT expects a .glb/.gltf written by meshret retarget")
    target = io.load_character(result)
    motion = io.load_motion(result)
    if source_motion is None:
        return build_result_scene(target, motion, max_frames=max_frames)
    src_motion, src = _clip_and_source(source_motion, source, mapping, animation)
    return build_scene(src, src_motion, target, motion, None, labels=("source", "result"), max_frames=max_frames)


def view(motion=None, source=None, target=None, *, result=None, ckpt=None, refine: int = 0, copy: bool = True,
         host: str = "127.0.0.1", port: int = 8080, play: bool = False, scene: ViewScene | None = None,
         max_frames: int | None = None, **kwargs):
    """Open the viewer (see :func:`prepare` / :func:`prepare_result`) and return the running
    :class:`~meshret.view.server.Viewer` (``viewer.url``; ``viewer.stop()`` ends it).

    ``meshret.view(motion, source, target, ckpt=...)``, ``meshret.view(result="out.glb",
    source_motion=...)`` or ``meshret.view(scene=...)`` with a prepared :class:`ViewScene`.
    """
    require_viser()
    from .server import Viewer

    if scene is None:
        if result is not None:
            scene = prepare_result(result, kwargs.pop("source_motion", None), source, max_frames=max_frames,
                                   **kwargs)
        else:
            scene = prepare(motion, source, target, ckpt=ckpt, refine=refine, copy=copy, max_frames=max_frames,
                            **kwargs)
    return Viewer(scene, host=host, port=port, play=play)


class _CallableModule(type(sys.modules[__name__])):
    """``meshret.view`` is this package (``import meshret.view`` sets the attribute to it), so the
    package itself is made callable for ``meshret.view(...)`` to be :func:`view`."""

    def __call__(self, *args, **kwargs):
        return view(*args, **kwargs)


sys.modules[__name__].__class__ = _CallableModule
