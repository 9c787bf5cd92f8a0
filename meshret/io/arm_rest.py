"""A rig bound with its arms lowered (an A-pose) read as if bound in the T-pose every clip assumes.

Copy, the network and every clip read a local rotation as a turn *from the rest pose*, and the shared
Mixamo characters and clips are all bound in a T-pose (upper arms within 6° of horizontal). A rig
bound in an A-pose (the Mixamo FBX spy, 33° below horizontal; the crowd character, 38°) given the
T-posed performer's "arm hanging" rotation turns its already lowered arm a further 90°, and the
arms cross in front of the groin. So at read time, before the conversion to the canonical skeleton
(:mod:`meshret.io.rig`), an upper arm more than :data:`ARM_REST_LIMIT_DEG` from horizontal is raised
to horizontal by the shortest turn about its shoulder joint (keeping its forward sweep), with the
whole arm below it (forearm, hand, fingers, twist joints) turned rigidly with it:

* the rig's rest transforms of that subtree are turned (:func:`straighten_rig`), so every pose the
  file holds, read relative to the new rest, is the same world pose (``R(t) · R_restᵀ`` picks up the
  turn), and :func:`~meshret.io.rig.rig_locals_from_canonical` gives the file's own joint transforms back;
* the mesh is re-bound: each vertex moves by its skin weight on that subtree times the turn
  (:func:`straighten_vertices`, linear blend skinning of the one pose, as Blender's "apply pose as
  rest pose" does).

A written glTF or BVH carries the raised rest (a glTF's mesh and bind matrices agree with it, a BVH's
OFFSETs are its bones); the animation is the same world motion. Upper arms within the limit (every
T-posed file in ``../shared/data``: the 10 Mixamo characters, the 3 glTF characters, all 197 BVH)
are left bit for bit.
"""

from __future__ import annotations

import numpy as np
import torch

from ..joint_map import JointMap
from ..rotations import shortest_arc_rotation
from ..skeleton import JOINT_INDEX
from .rig import SourceRig

#: An upper arm whose rest direction is more than this many degrees above or below horizontal is raised.
ARM_REST_LIMIT_DEG = 15.0

_ARMS = (("LeftArm", "LeftForeArm", 1.0), ("RightArm", "RightForeArm", -1.0))


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) float64 shortest turn taking the unit direction ``a`` onto ``b`` (:func:`meshret.rotations.shortest_arc_rotation`)."""
    return shortest_arc_rotation(torch.from_numpy(a)[None], torch.from_numpy(b)[None])[0].numpy()


def arm_rest_turns(rig: SourceRig, jmap: JointMap, limit_deg: float = ARM_REST_LIMIT_DEG) -> dict[int, np.ndarray]:
    """Per upper arm to raise: ``{rig joint index: (3, 3) turn in the file's frame}`` (empty for a T-posed rig).

    An upper arm's rest direction is LeftArm -> LeftForeArm (rig joints). Its target is the same
    direction with the vertical part removed; an arm within 17° of vertical has no usable sweep and
    goes to the side the body's left (or right) points to.
    """
    from .rig import rig_facing

    turns = {}
    for arm, fore, side in _ARMS:
        a, f = jmap.source[JOINT_INDEX[arm]], jmap.source[JOINT_INDEX[fore]]
        if a is None or f is None:
            continue
        d = rig.rest_global[f, :3, 3] - rig.rest_global[a, :3, 3]
        n = np.linalg.norm(d)
        if n < 1e-9:
            continue
        d = d / n
        if np.degrees(np.arcsin(np.clip(abs(d[1]), 0.0, 1.0))) <= limit_deg:
            continue
        h = np.array([d[0], 0.0, d[2]])
        if np.linalg.norm(h) < 0.3:
            h = rig_facing(rig, jmap) @ np.array([side, 0.0, 0.0])
        turns[a] = _turn(d, h / np.linalg.norm(h))
    return turns


def _subtree(parents: list[int], top: int) -> np.ndarray:
    """(J,) bool: ``top`` and every joint below it (parents come first)."""
    inside = np.zeros(len(parents), dtype=bool)
    inside[top] = True
    for j, p in enumerate(parents):
        if p >= 0 and inside[p]:
            inside[j] = True
    return inside


def _about(turn: np.ndarray, pivot: np.ndarray) -> np.ndarray:
    """(4, 4) the turn about the point ``pivot`` (cm)."""
    M = np.eye(4)
    M[:3, :3] = turn
    M[:3, 3] = pivot - turn @ pivot
    return M


def straighten_rig(rig: SourceRig, turns: dict[int, np.ndarray]) -> SourceRig:
    """The rig with each turned upper arm's subtree of rest transforms turned about its shoulder joint.

    ``meta["arm_rest_raised_deg"]`` records the angle per turned joint name (for ``meshret inspect``).
    """
    if not turns:
        return rig
    rest = rig.rest_global.copy()
    meta = dict(rig.meta)
    raised = {}
    end_sites = {int(k): np.asarray(v, dtype=np.float64) for k, v in meta.get("end_sites", {}).items()}
    for a, turn in turns.items():
        M = _about(turn, rig.rest_global[a, :3, 3])
        inside = _subtree(rig.parents, a)
        rest[inside] = M @ rest[inside]
        raised[rig.names[a]] = float(np.degrees(np.arccos(np.clip((np.trace(turn) - 1) / 2, -1.0, 1.0))))
        end_sites.update({j: turn @ end_sites[j] for j in np.flatnonzero(inside) if j in end_sites})
    if "offsets" in meta:  # a BVH's world-aligned OFFSETs: those of the raised rest, so a written BVH agrees
        pos = rest[:, :3, 3]
        meta["offsets"] = [list(pos[j] - (pos[p] if p >= 0 else 0)) for j, p in enumerate(rig.parents)]
    if "end_sites" in meta:
        meta["end_sites"] = {k: list(v) for k, v in end_sites.items()}
    meta["arm_rest_raised_deg"] = raised
    return SourceRig(rig.names, rig.parents, rest, meta)


def straighten_vertices(vertices: np.ndarray, weights: np.ndarray, rig: SourceRig,
                        turns: dict[int, np.ndarray]) -> np.ndarray:
    """(V, 3) rest vertices (the file's frame, cm) re-bound with the raised arms.

    Args:
        vertices: (V, 3) bind-pose vertices, cm, in the frame of ``rig.rest_global`` (before the turn).
        weights: (V, J) skin weights on the rig's joints (rows sum to 1).
        rig: the rig *before* :func:`straighten_rig`.
    """
    v = np.asarray(vertices, dtype=np.float64)
    if not turns:
        return v
    out = v.copy()
    w = np.asarray(weights, dtype=np.float64)
    for a, turn in turns.items():
        pivot = rig.rest_global[a, :3, 3]
        share = w[:, _subtree(rig.parents, a)].sum(1, keepdims=True)
        out += share * ((v - pivot) @ turn.T + pivot - v)
    return out


def raise_arms(rig: SourceRig, jmap: JointMap, vertices: np.ndarray, weights: np.ndarray
               ) -> tuple[SourceRig, np.ndarray]:
    """A character file's rig and (V, 3) bind-pose vertices (file frame, cm) with an A-posed bind raised to
    the T-pose (:func:`arm_rest_turns`, :func:`straighten_vertices`, :func:`straighten_rig`); ``weights``
    (V, J) on the rig's joints. Unchanged (vertices as float64) for a T-posed rig."""
    turns = arm_rest_turns(rig, jmap)
    return straighten_rig(rig, turns), straighten_vertices(vertices, weights, rig, turns)


def arm_rest_line(rig: SourceRig) -> str:
    """``rest: arms raised to the T-pose (LeftArm 32.6°, RightArm 33.1°)`` for a straightened rig, else
    ``rest: T-pose (arms within 15° of horizontal)`` (``meshret inspect``)."""
    raised = rig.meta.get("arm_rest_raised_deg")
    if not raised:
        return f"rest: T-pose (arms within {ARM_REST_LIMIT_DEG:g}° of horizontal)"
    return "rest: arms raised to the T-pose (" + ", ".join(f"{k} {v:.1f}°" for k, v in raised.items()) + ")"
