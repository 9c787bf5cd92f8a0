"""Animation listing of glTF files for ``meshret inspect``."""

from __future__ import annotations


def animation_lines(path) -> list[str]:
    from ..io.gltf import list_gltf_animations

    anims = list_gltf_animations(path)
    if not anims:
        return ["animations: none"]
    lines = [f"animations: {len(anims)}"]
    for name, duration, keys in anims:
        lines.append(f"  {name}: {duration:.2f} s, {keys} keys (sampled at 30 fps: {int(round(duration * 30)) + 1} frames)")
    return lines
