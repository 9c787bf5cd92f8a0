"""MeshRet: geometry-aware skinned motion retargeting (Ye et al., NeurIPS 2024).

The public names are imported on first use (PEP 562 ``__getattr__``), so ``import meshret`` — and
``meshret --help`` — do not pay for torch until a tensor is needed.
"""

from .version import __version__  # noqa: E402,F401

from .errors import MeshretError  # noqa: E402  (light: no torch)
from . import plugins  # noqa: E402,F401  (light; the registries' first use loads the built-in components and plugins)

#: module -> the public names it defines, each imported on first access
_LAZY_NAMES = {
    ".character": ("Character",),
    ".motion": ("Motion",),
    ".skeleton": ("Skeleton", "CANONICAL_JOINTS", "CANONICAL_PARENTS"),
    ".retarget": ("Retargeter", "write_motion"),
}
#: subpackages imported on first access (``meshret.view(...)`` is ``meshret.view.view(...)``: the package is callable)
_LAZY_PACKAGES = ("samples", "view")
_LAZY = {name: (module, name) for module, names in _LAZY_NAMES.items() for name in names}
_LAZY.update({name: ("." + name, None) for name in _LAZY_PACKAGES})


def load_character(path, **kwargs):
    """Load a character (``.npz``, ``.glb``/``.gltf``, ``.fbx``), mapped to the canonical skeleton."""
    from .io import load_character as _load

    return _load(path, **kwargs)


def load_motion(path, character=None, **kwargs):
    """Load a motion (``.bvh``, ``.glb``/``.gltf`` animation, ``.fbx``) on the canonical skeleton."""
    from .io import load_motion as _load

    return _load(path, character=character, **kwargs)


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module, attr = _LAZY[name]
        value = importlib.import_module(module, __name__)
        value = value if attr is None else getattr(value, attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'meshret' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["Retargeter", "write_motion", "Character", "Motion", "Skeleton", "MeshretError", "CANONICAL_JOINTS",
           "CANONICAL_PARENTS", "load_character", "load_motion", "samples", "view"]
