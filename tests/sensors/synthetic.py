"""Test characters that need no data files: an analytic cylinder and meshret's own generated bodies."""

from __future__ import annotations

import functools
import math
import os

import numpy as np
import pytest
import torch

from meshret.character import Character
from meshret.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, Skeleton

#: A T-pose for the canonical skeleton, cm (Y up, facing +Z, left = +X).
T_POSE = {
    "Hips": (0, 100, 0), "Spine": (0, 110, 0), "Spine1": (0, 120, 0), "Spine2": (0, 130, 0),
    "Neck": (0, 145, 0), "Head": (0, 155, 0),
    "LeftUpLeg": (10, 95, 0), "LeftLeg": (10, 52, 0), "LeftFoot": (10, 8, 0), "LeftToeBase": (10, 0, 12),
    "RightUpLeg": (-10, 95, 0), "RightLeg": (-10, 52, 0), "RightFoot": (-10, 8, 0), "RightToeBase": (-10, 0, 12),
    "LeftShoulder": (5, 140, 0), "LeftArm": (15, 140, 0), "LeftForeArm": (40, 140, 0), "LeftHand": (65, 140, 0),
    "RightShoulder": (-5, 140, 0), "RightArm": (-15, 140, 0), "RightForeArm": (-40, 140, 0),
    "RightHand": (-65, 140, 0),
}

CYL_RADIUS = 3.0  #: apothem (facet-centre distance from the axis), cm
CYL_SEGMENTS = 64  #: facets around; a multiple of 4 so φ ∈ {0, π/2, π, 3π/2} hits facet centres
CYL_RINGS = 9  #: rings along the axis (hits never touch a cap-rim vertex)


def t_pose_skeleton() -> Skeleton:
    pos = torch.tensor([T_POSE[n] for n in CANONICAL_JOINTS], dtype=torch.float32)
    return Skeleton.from_rest_positions(CANONICAL_JOINTS, CANONICAL_PARENTS, pos)


def cylinder_mesh(a, b, apothem=CYL_RADIUS, segments=CYL_SEGMENTS, rings=CYL_RINGS, extend=5.0,
                  forward=(0.0, 0.0, 1.0)):
    """A capped prism around the segment a→b (extended by ``extend`` at both ends).

    Facet centres lie at angles ``2πk/segments`` from ``forward`` towards ``forward × axis``,
    at distance ``apothem`` from the axis. Returns vertices (V, 3), faces (F, 3) (outward winding).
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    axis = (b - a) / np.linalg.norm(b - a)
    f = np.asarray(forward, float)
    f = f - (f @ axis) * axis
    f /= np.linalg.norm(f)
    o = np.cross(f, axis)
    R = apothem / math.cos(math.pi / segments)  # vertex radius
    theta = (np.arange(segments) + 0.5) * 2 * math.pi / segments  # vertices between facet centres
    ring_dir = np.cos(theta)[:, None] * f + np.sin(theta)[:, None] * o
    xs = np.linspace(-extend, np.linalg.norm(b - a) + extend, rings)
    verts = [a + x * axis + R * ring_dir for x in xs]
    V = np.concatenate(verts)
    faces = []
    for r in range(rings - 1):
        for k in range(segments):
            k1 = (k + 1) % segments
            i0, i1 = r * segments + k, r * segments + k1
            j0, j1 = i0 + segments, i1 + segments
            faces += [(i0, i1, j1), (i0, j1, j0)]
    # caps: own centre vertex and own rim copies
    for end, sign in ((0, -1), (rings - 1, 1)):
        base = len(V)
        centre = a + xs[end] * axis
        V = np.concatenate([V, centre[None], centre + R * ring_dir])
        for k in range(segments):
            k1 = (k + 1) % segments
            faces.append((base, base + 1 + k1, base + 1 + k) if sign < 0 else (base, base + 1 + k, base + 1 + k1))
    F = np.asarray(faces, dtype=np.int64)
    # orient outward: side normals away from the axis, cap normals along ∓axis
    n_side = (rings - 1) * segments * 2
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    rel = tri.mean(1) - a
    radial = rel - (rel @ axis)[:, None] * axis
    outward = radial.copy()
    outward[n_side:] = np.sign((rel[n_side:] @ axis) - 0.5 * np.linalg.norm(b - a))[:, None] * axis
    flip = (n * outward).sum(1) < 0
    F[flip] = F[flip][:, ::-1]
    return V, F


def cylinder_character(joint="LeftArm", child="LeftForeArm", **kw) -> Character:
    """A character whose whole mesh is a prism around ``joint → child``, all skin weight on ``joint``."""
    skel = t_pose_skeleton()
    rest = skel.rest_positions.numpy()
    V, F = cylinder_mesh(rest[JOINT_INDEX[joint]], rest[JOINT_INDEX[child]], **kw)
    W = np.zeros((len(V), 22), dtype=np.float32)
    W[:, JOINT_INDEX[joint]] = 1.0
    return Character(name=f"cylinder_{joint}", vertices=V, faces=F, skeleton=skel, weights=W, height=180.0,
                     arm_radius=CYL_RADIUS)


#: Generated bodies the sensor and field checks run on: the default, the thickest and the big-headed preset.
GENERATED = ("average", "obese", "cartoon")


@functools.lru_cache(maxsize=None)
def generated_character(preset: str = "average") -> Character:
    """A body of meshret's procedural generator (:mod:`meshret.procedural.bodies`): a watertight, skinned,
    Mixamo-proportioned T-pose (cm, Y up, facing +Z); built once per preset per session (about a second)."""
    from meshret.procedural.bodies import make_character

    return make_character(preset, seed=0)


def character(name: str) -> Character:
    """``generated:<preset>`` (no data needed) or a shared Mixamo character (skipped when ../shared is absent)."""
    if name.startswith("generated:"):
        return generated_character(name.split(":", 1)[1])
    import meshret
    from tests.conftest import shared_path

    return meshret.load_character(shared_path("mixamo", "characters", f"{name}.npz"))


@pytest.fixture(autouse=True, scope="session")
def sensor_cache_dir(tmp_path_factory):
    """Point the on-disk sensor cache at a temporary folder for the whole session."""
    old = os.environ.get("MESHRET_CACHE")
    os.environ["MESHRET_CACHE"] = str(tmp_path_factory.mktemp("sensor_cache"))
    yield os.environ["MESHRET_CACHE"]
    if old is None:
        os.environ.pop("MESHRET_CACHE", None)
    else:
        os.environ["MESHRET_CACHE"] = old
