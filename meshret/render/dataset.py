"""Contact sheet of the procedural dataset: every body at rest, and one action on three bodies."""

from __future__ import annotations

from pathlib import Path

import torch

from ..kinematics import forward_kinematics, skin, skinning_transforms
from ..skeleton import CANONICAL_PARENTS
from ..procedural.build import load_index, load_procedural_character, load_procedural_clips


def posed_vertices(character, rotations, root):
    """(V, 3) vertices of one frame: rotations (22, 3, 3) or (22, 6), root (3,)."""
    from ..rotations import rotation_6d_to_matrix

    if rotations.shape[-1] == 6:
        rotations = rotation_6d_to_matrix(rotations)
    rot, pos = forward_kinematics(rotations, root, character.skeleton.offsets, CANONICAL_PARENTS)
    return skin(character.vertices, character.weights, *skinning_transforms(rot, pos, character.rest_joints))


def contact_sheet(folder, out, action: str = "clap", frames: int = 4, bodies: int = 3) -> Path:
    from .mesh import render_panels

    index = load_index(folder)
    names = [c["name"] for c in index["characters"]]
    chars = {n: load_procedural_character(folder, n) for n in names}
    panels = [dict(vertices=c.vertices, faces=c.faces, title=f"{n[5:]} {c.height:.0f} cm") for n, c in chars.items()]
    picks = [names[0], names[min(2, len(names) - 1)], names[min(5, len(names) - 1)]][:bodies]
    for n in picks:
        clips = load_procedural_clips(folder, n)["clips"]
        clip = next((c for c in clips if c["action"] == action), clips[0])
        T = clip["rotations"].shape[0]
        for k in torch.linspace(0, T - 1, frames + 2)[1:-1].round().long().tolist():
            v = posed_vertices(chars[n], clip["rotations"][k], clip["root"][k])
            panels.append(dict(vertices=v, faces=chars[n].faces, title=f"{n[5:]} {clip['motion']} f{k}",
                               view="three_quarter"))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cols = max(frames, 8)
    return render_panels(panels, out, cols=cols, size=1.6, dpi=80,
                         title="meshret procedural bodies (rest) and one action on three bodies")
