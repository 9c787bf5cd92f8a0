"""MeshRet: geometry-aware skinned motion retargeting (Ye et al., NeurIPS 2024)."""

from .version import __version__  # noqa: E402,F401

from .character import Character  # noqa: E402
from .errors import MeshretError  # noqa: E402
from . import plugins  # noqa: E402,F401  (the registries' first use loads the built-in components and plugins)
from .motion import Motion  # noqa: E402
from .skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, Skeleton  # noqa: E402


def load_character(path, **kwargs):
    """Load a character (``.npz``, ``.glb``/``.gltf``, ``.fbx``), mapped to the canonical skeleton."""
    from .io import load_character as _load

    return _load(path, **kwargs)


def load_motion(path, character=None, **kwargs):
    """Load a motion (``.bvh``, ``.glb``/``.gltf`` animation, ``.fbx``) on the canonical skeleton."""
    from .io import load_motion as _load

    return _load(path, character=character, **kwargs)


def __getattr__(name):
    if name == "Retargeter":
        from .retarget import Retargeter

        return Retargeter
    if name == "write_motion":
        from .retarget import write_motion

        return write_motion
    raise AttributeError(f"module 'meshret' has no attribute {name!r}")


__all__ = ["Retargeter", "write_motion", "Character", "Motion", "Skeleton", "MeshretError", "CANONICAL_JOINTS", "CANONICAL_PARENTS",
           "load_character", "load_motion"]
