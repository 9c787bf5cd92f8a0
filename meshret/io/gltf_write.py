"""The animated-GLB writer moved to :mod:`meshret.io.gltf.writer`; this name keeps existing imports working."""

from .gltf.writer import M_PER_CM, write_gltf_animation

__all__ = ["write_gltf_animation", "M_PER_CM"]
