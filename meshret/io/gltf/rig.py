"""The rig of a glTF file: all skins merged into one, bind transforms, the unit rule (see :mod:`meshret.io.gltf`)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ...errors import FileFormatError
from ..rig import SourceRig
from .document import _Doc, _load
from .transforms import rigid_cm

#: Factor from glTF metres to centimetres.
UNIT_SCALE = 100.0
#: A bind-pose figure whose largest extent exceeds this many world units is taken to be in cm already.
CM_THRESHOLD = 20.0
#: The largest extent (cm) a figure read by the rule above may have and be kept as it is: outside it the
#: file's units are taken to be wrong and the factor is moved by powers of ten (see :func:`unit_for_extent`).
PLAUSIBLE_EXTENT_CM = (50.0, 800.0)
#: The largest extent (cm) a rescaled figure is brought nearest to (a standing adult, or one in a T-pose).
TYPICAL_EXTENT_CM = 170.0


def unit_for_extent(extent: float) -> tuple[float, str | None]:
    """The factor from file units to centimetres for a figure whose largest bind-pose side is ``extent``.

    The glTF rule first: metres (x :data:`UNIT_SCALE`), or centimetres when ``extent`` exceeds
    :data:`CM_THRESHOLD`. When that reads the figure outside :data:`PLAUSIBLE_EXTENT_CM` the file's
    declared unit is taken to be wrong (an FBX authored in millimetres but declaring centimetres comes
    through Blender 10x too large, the spy of ``../shared/data/fbx`` reads 24 cm wide by the rule), and
    the factor is multiplied by the power of ten that brings the extent nearest
    :data:`TYPICAL_EXTENT_CM` (on a log scale).

    Returns:
        ``(unit, note)``: the factor and, when the rule was overridden, one line saying so (else None).
    """
    unit = 1.0 if extent > CM_THRESHOLD else UNIT_SCALE
    lo, hi = PLAUSIBLE_EXTENT_CM
    if extent <= 0 or lo <= extent * unit <= hi:
        return unit, None
    decades = round(float(np.log10(TYPICAL_EXTENT_CM / (extent * unit))))
    scaled = unit * 10.0 ** decades
    named = "centimetres" if unit == 1.0 else "metres"
    return scaled, (f"the figure is {extent:.4g} units across; read in {named} it would be "
                    f"{extent * unit:.4g} cm, outside {lo:.0f}-{hi:.0f} cm, so it is read x{scaled:g} "
                    f"({extent * scaled:.4g} cm): rescale it in the authoring tool if that is wrong")


@dataclass
class _RigData:
    rig: SourceRig
    info: dict
    joint_nodes: list[int]
    skin_rows: list[np.ndarray]  # per skin: rig index of each skin joint
    skin_space: list[np.ndarray]  # per skin: (4, 4) mesh vertex space -> world (file units)
    unit: float


def _mesh_nodes(doc: _Doc) -> list[int]:
    """Nodes of the scene that carry a mesh, in depth-first order."""
    return [i for i in doc.order if i in doc.in_scene and doc.gltf.nodes[i].mesh is not None]


def _ibms(doc: _Doc, s: int) -> np.ndarray:
    skin = doc.gltf.skins[s]
    J = len(skin.joints)
    if skin.inverseBindMatrices is None:
        return np.tile(np.eye(4), (J, 1, 1))
    m = doc.accessor(skin.inverseBindMatrices)
    if m.shape != (J, 16) and not (m.shape[1] == 16 and m.shape[0] >= J):
        raise FileFormatError(doc.path, f"skin {s} ({skin.name!r}): inverseBindMatrices hold {m.shape[0]} "
                                        f"matrices for {J} joints")
    return m[:J].reshape(J, 4, 4).transpose(0, 2, 1)  # column major


def _rig_data(doc: _Doc) -> _RigData:
    g = doc.gltf
    path = doc.path
    if not g.skins:
        raise FileFormatError(path, "has no skin (no 'skins'): a rigged character or an animation needs one")
    mesh_nodes = _mesh_nodes(doc)
    bad_mesh = [m for m in mesh_nodes if not 0 <= g.nodes[m].mesh < len(g.meshes)]
    if bad_mesh:
        raise FileFormatError(path, f"nodes {bad_mesh} name a mesh index outside 0..{len(g.meshes) - 1}")
    joint_set: set[int] = set()
    skins_info, binds, spaces = [], [], []
    for s, skin in enumerate(g.skins):
        joints = [int(j) for j in skin.joints or []]
        bad = [j for j in joints if not 0 <= j < len(g.nodes)]
        if bad or not joints:
            raise FileFormatError(path, f"skin {s} ({skin.name!r}): joint node indices {bad or 'missing'} "
                                        f"are not nodes 0..{len(g.nodes) - 1}")
        joint_set.update(joints)
        users = [m for m in mesh_nodes if g.nodes[m].skin == s]
        try:
            inv = np.linalg.inv(_ibms(doc, s))
        except np.linalg.LinAlgError as exc:
            raise FileFormatError(path, f"skin {s} ({skin.name!r}): an inverse bind matrix is singular") from exc
        W_nodes = doc.rest_world[joints]
        W_m = doc.rest_world[users[0]] if users else np.eye(4)
        cand = {"mesh": W_m @ inv, "world": inv}
        scale = max(1e-12, np.abs(W_nodes).max())
        err = {k: float(np.abs(v - W_nodes).max() / scale) for k, v in cand.items()}
        space = "world" if err["world"] < 0.5 * err["mesh"] else "mesh"
        binds.append(cand[space])
        spaces.append(W_m if space == "mesh" else np.eye(4))
        skins_info.append({"index": s, "name": skin.name, "joints": len(joints), "mesh_nodes": users,
                           "bind_space": space, "bind_vs_nodes": err})
    joint_nodes = [i for i in doc.order if i in joint_set]
    row = {n: k for k, n in enumerate(joint_nodes)}
    parents = []
    for n in joint_nodes:
        p = doc.parent[n]
        while p >= 0 and p not in row:
            p = doc.parent[p]
        parents.append(row[p] if p >= 0 else -1)
    # bind transforms of the merged rig (file units); a joint in several skins keeps its first
    rest = np.full((len(joint_nodes), 4, 4), np.nan)
    mismatch = 0.0
    skin_rows = []
    for s, skin in enumerate(g.skins):
        rows = np.array([row[int(j)] for j in skin.joints], dtype=np.int64)
        skin_rows.append(rows)
        for k, r in enumerate(rows):
            if np.isnan(rest[r, 0, 0]):
                rest[r] = binds[s][k]
            else:
                mismatch = max(mismatch, float(np.abs(rest[r, :3, 3] - binds[s][k][:3, 3]).max()))
    # unit heuristic: the extent of the bind-pose skinned mesh in world units
    pts = []
    for m in mesh_nodes:
        s = g.nodes[m].skin
        if s is None or not 0 <= s < len(g.skins):
            continue
        for prim in g.meshes[g.nodes[m].mesh].primitives:
            if prim.attributes.POSITION is not None:
                p = doc.accessor(prim.attributes.POSITION)
                M = spaces[s]
                pts.append(p @ M[:3, :3].T + M[:3, 3])
    pts = np.concatenate(pts) if pts else rest[:, :3, 3]
    extent = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
    unit, unit_note = unit_for_extent(extent)
    if unit_note:
        warnings.warn(f"{path}: {unit_note}", stacklevel=4)
    rest_cm = rigid_cm(rest, unit)
    names = [doc.name(n) for n in joint_nodes]
    info = {
        "unit_scale": unit, "extent_file_units": extent, "unit_note": unit_note, "skins": skins_info, "joint_nodes": joint_nodes,
        "shared_joint_bind_mismatch_cm": mismatch * unit, "mesh_nodes": mesh_nodes,
    }
    rig = SourceRig(names, parents, rest_cm, {"format": "gltf", "nodes": joint_nodes, "unit_scale": unit,
                                              "source": str(path)})
    return _RigData(rig, info, joint_nodes, skin_rows, spaces, unit)


def read_gltf_rig(path):
    """The rig of a glTF file: all skins merged into one :class:`SourceRig` (cm, Y up).

    Returns:
        ``(rig, info)``; ``rig.rest_global`` are the joints' bind world transforms (rigid, cm),
        ``rig.meta["nodes"]`` the glTF node of each joint. ``info`` holds ``unit_scale`` (the factor
        applied after the node transforms: 100 or 1, or another power of ten for a figure the rule
        reads implausibly large or small, see :func:`unit_for_extent`), ``extent_file_units``,
        ``unit_note`` (that override in words, or None), ``skins`` (per skin: name,
        joint count, mesh nodes using it and ``bind_space``: ``"mesh"`` or ``"world"``, see the module
        notes), ``joint_nodes`` and ``shared_joint_bind_mismatch_cm`` (how far the bind positions of a
        joint shared by several skins disagree).

    Raises:
        FileFormatError: unreadable file or no skin.
    """
    doc = _load(path)
    data = _rig_data(doc)
    return data.rig, data.info
