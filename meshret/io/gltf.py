"""Reader of skinned glTF 2.0 characters and their animations (``.glb`` and ``.gltf``).

What is read
    * the rig: the union of the joints of *all* skins (joints shared by several skins, such as a
      visor skin on the head, are one joint), ordered parents first (depth-first over the node
      tree); a node above the joints that is not a joint itself (an ``Armature`` or ``Character``
      node) is no joint, but its transform is part of every joint's world transform;
    * the character: every skinned triangle primitive of the scene, merged into one mesh (vertices
      concatenated, faces offset), its ``JOINTS_n``/``WEIGHTS_n`` sets scattered into one ``(V, J)``
      weight matrix over the merged rig and renormalised to sum 1;
    * animations: node TRS channels (``LINEAR`` with slerp for rotations, ``STEP``, ``CUBICSPLINE``
      Hermite splines), sampled at a fixed frame rate; nodes without a channel keep their rest TRS.

Bind pose and the space of the mesh
    glTF skinning is ``v' = Σ_j w_j · G_j · IBM_j · v`` with ``G_j`` the joint's world transform and
    ``IBM_j`` its inverse bind matrix. The bind (rest) world transform of a joint is therefore
    ``B_j = M · IBM_j⁻¹`` and the rest vertex is ``M · v``, where ``M`` maps the mesh's vertex space to
    the world. Exporters disagree on ``M``: older ones (``blendergltf``, Soldier.glb, three.js
    examples) store vertices and bind matrices in the *skinned mesh node's* space, ``M`` = the mesh
    node's world transform (what three.js and the Blender importer do); Blender's current exporter
    (Ely.glb, Mannequin.glb) stores them in *world* space and parents the mesh node under a scaled
    ``Armature`` node whose transform must then be ignored (the glTF specification's rule). For every
    skin both candidates are tried and the one whose bind transforms agree with the node tree's rest
    transforms is kept (the mesh node's space when both agree or neither clearly wins); the choice is
    reported per skin in ``info["skins"][k]["bind_space"]``. Either way ``G_j(t) · B_j⁻¹`` applied to
    the rest vertex reproduces the file's skinning exactly. Missing inverse bind matrices are
    identities (specification).

Units (centimetres, Y up)
    glTF is in metres, Y up. All node transforms (an armature node often carries a 0.01 scale and a
    ±90° rotation about X) are applied first; the result is then multiplied by :data:`UNIT_SCALE`
    (100) -- unless the file is clearly in centimetres already, which is decided by the extent of the
    bind-pose skinned mesh in world units (its largest bounding-box side; the joints' extent when
    there is no mesh): more than :data:`CM_THRESHOLD` (20) units means centimetres (no person is
    20 m tall; few are 20 cm), and no scaling is done. Joint frames are made rigid: the (uniform)
    scale of a world joint transform is removed and its translation converted to cm. The skinning
    matrices ``G(t)·B⁻¹`` are unchanged by this as long as a joint's world scale is the same at rest
    and in the animation (the scale cancels). :func:`meshret.io.gltf_write.write_gltf_animation`
    writes metres without scale nodes, so its files come back in cm exactly.
"""

from __future__ import annotations

import base64
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ..character import Character
from ..errors import FileFormatError
from ..joint_map import map_joints
from ..motion import Motion
from .rig import SourceRig, canonical_pose_from_globals, canonical_skeleton_from_rig, fold_weights

__all__ = [
    "read_gltf_rig", "read_gltf_character", "read_gltf_skin", "list_gltf_animations", "read_gltf_motion",
    "sample_gltf_animation", "read_accessor", "facing_direction", "GltfSkin", "UNIT_SCALE", "CM_THRESHOLD",
]

#: Factor from glTF metres to centimetres.
UNIT_SCALE = 100.0
#: A bind-pose figure whose largest extent exceeds this many world units is taken to be in cm already.
CM_THRESHOLD = 20.0

_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORM_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_UNSUPPORTED_EXT = ("KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression")


# ----------------------------------------------------------------------------------------------
# small numpy helpers: quaternions (x, y, z, w, as glTF), TRS, rigid frames


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w; normalised here) -> (..., 3, 3) rotation matrices."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.clip(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12, None)
    x, y, z, w = np.moveaxis(q, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def matrix_to_quat(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices -> (..., 4) unit quaternions (x, y, z, w), w >= 0."""
    from scipy.spatial.transform import Rotation

    R = np.asarray(R, dtype=np.float64)
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(R.shape[:-2] + (4,))
    return np.where(q[..., 3:4] < 0, -q, q)


def slerp(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Shortest-path spherical interpolation of (..., 4) quaternions with (...) weights."""
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    d = np.sum(q0 * q1, axis=-1)
    q1 = np.where(d[..., None] < 0, -q1, q1)
    d = np.abs(d)
    u = np.asarray(u, dtype=np.float64)
    theta = np.arccos(np.clip(d, -1.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-6
    s_safe = np.where(small, 1.0, s)
    a = np.where(small, 1 - u, np.sin((1 - u) * theta) / s_safe)
    b = np.where(small, u, np.sin(u * theta) / s_safe)
    q = a[..., None] * q0 + b[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def trs_matrix(t, q, s) -> np.ndarray:
    """(..., 4, 4) from translation (..., 3), quaternion (..., 4) and scale (..., 3): T · R · S."""
    t, q, s = (np.asarray(a, dtype=np.float64) for a in (t, q, s))
    shape = np.broadcast_shapes(t.shape[:-1], q.shape[:-1], s.shape[:-1])
    M = np.zeros(shape + (4, 4))
    M[..., :3, :3] = quat_to_matrix(q) * s[..., None, :]
    M[..., :3, 3] = t
    M[..., 3, 3] = 1.0
    return M


def decompose_trs(M: np.ndarray):
    """Translation, quaternion and scale of a (4, 4) affine matrix (shear is dropped)."""
    M = np.asarray(M, dtype=np.float64)
    L = M[:3, :3]
    s = np.linalg.norm(L, axis=0)
    if np.linalg.det(L) < 0:
        s[0] = -s[0]
    R = _rotation_part(L / np.where(np.abs(s) < 1e-12, 1.0, s))
    return M[:3, 3].copy(), matrix_to_quat(R), s


def _rotation_part(L: np.ndarray) -> np.ndarray:
    """The nearest rotation (polar decomposition) of (..., 3, 3) linear maps."""
    u, _, vt = np.linalg.svd(L)
    d = np.sign(np.linalg.det(u @ vt))
    u = u.copy()
    u[..., :, -1] *= d[..., None]
    return u @ vt


def rigid_cm(M: np.ndarray, unit: float) -> np.ndarray:
    """World transforms (..., 4, 4) in file units -> rigid transforms in cm (scale removed, t · unit)."""
    M = np.asarray(M, dtype=np.float64)
    out = np.zeros_like(M)
    out[..., :3, :3] = _rotation_part(M[..., :3, :3])
    out[..., :3, 3] = M[..., :3, 3] * unit
    out[..., 3, 3] = 1.0
    return out


# ----------------------------------------------------------------------------------------------
# the document: buffers, accessors, node tree


_CACHE: dict = {}
_CACHE_SIZE = 4


def _load(path) -> "_Doc":
    """The parsed document; the last few are cached by (path, mtime, size) since parsing dominates the cost."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(path, "no such glTF file")
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    doc = _CACHE.get(key)
    if doc is None:
        doc = _parse(path)
        if len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = doc
    return doc


def _parse(path: Path) -> "_Doc":
    import pygltflib

    try:
        gltf = pygltflib.GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises several types on corrupt files
        raise FileFormatError(path, f"not a readable glTF 2.0 file ({type(exc).__name__}: {exc})") from exc
    if gltf is None:
        raise FileFormatError(path, "not a readable glTF 2.0 file (pygltflib returned nothing)")
    bad = [e for e in (gltf.extensionsRequired or []) if e in _UNSUPPORTED_EXT]
    if bad:
        raise FileFormatError(path, f"uses compressed geometry {bad}, which this reader does not decode; "
                                    "re-export the file without compression")
    return _Doc(gltf, path)


class _Doc:
    """A loaded glTF with cached buffers and its node tree."""

    def __init__(self, gltf, path: Path):
        self.gltf = gltf
        self.path = path
        self._buffers: dict[int, bytes] = {}
        n = len(gltf.nodes)
        self.parent = [-1] * n
        for i, node in enumerate(gltf.nodes):
            for c in node.children or []:
                if not 0 <= c < n:
                    raise FileFormatError(path, f"node {i} ({node.name!r}) has a child index {c} outside 0..{n - 1}")
                if self.parent[c] >= 0:
                    raise FileFormatError(path, f"node {c} has two parents ({self.parent[c]} and {i})")
                self.parent[c] = i
        # depth-first pre-order: the default scene's roots first, then any other parentless nodes
        roots = []
        if gltf.scenes:
            sc = gltf.scene if gltf.scene is not None and 0 <= gltf.scene < len(gltf.scenes) else 0
            roots = [r for r in (gltf.scenes[sc].nodes or []) if 0 <= r < n and self.parent[r] < 0]
        self.scene_roots = list(roots)
        roots += [i for i in range(n) if self.parent[i] < 0 and i not in roots]
        order, seen = [], set()
        for r in roots:
            stack = [r]
            while stack:
                i = stack.pop()
                if i in seen:
                    raise FileFormatError(path, f"the node tree has a cycle through node {i}")
                seen.add(i)
                order.append(i)
                stack.extend(reversed(gltf.nodes[i].children or []))
        if len(order) != n:
            raise FileFormatError(path, "the node tree has a cycle")
        self.order = order
        in_scene = set()
        for r in self.scene_roots:
            stack = [r]
            while stack:
                i = stack.pop()
                in_scene.add(i)
                stack.extend(gltf.nodes[i].children or [])
        self.in_scene = in_scene if self.scene_roots else set(range(n))
        self.rest_local = np.stack([self.node_local(i) for i in range(n)]) if n else np.zeros((0, 4, 4))
        self.rest_world = self.worlds(self.rest_local[None])[0] if n else np.zeros((0, 4, 4))

    def name(self, node: int) -> str:
        nm = self.gltf.nodes[node].name
        return nm if nm else f"node{node}"

    def node_trs(self, i: int):
        """Rest translation, rotation (x, y, z, w) and scale of node ``i`` (a matrix is decomposed)."""
        node = self.gltf.nodes[i]
        if node.matrix is not None and len(node.matrix) == 16:
            return decompose_trs(np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T)
        t = np.asarray(node.translation if node.translation is not None else [0, 0, 0], dtype=np.float64)
        q = np.asarray(node.rotation if node.rotation is not None else [0, 0, 0, 1], dtype=np.float64)
        s = np.asarray(node.scale if node.scale is not None else [1, 1, 1], dtype=np.float64)
        return t, q, s

    def node_local(self, i: int) -> np.ndarray:
        node = self.gltf.nodes[i]
        if node.matrix is not None and len(node.matrix) == 16:
            return np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T  # column major
        return trs_matrix(*self.node_trs(i))

    def worlds(self, local: np.ndarray) -> np.ndarray:
        """(T, N, 4, 4) world transforms from (T, N, 4, 4) local transforms of all nodes."""
        world = np.empty_like(local)
        for i in self.order:
            p = self.parent[i]
            world[:, i] = local[:, i] if p < 0 else world[:, p] @ local[:, i]
        return world

    def buffer(self, i: int) -> bytes:
        if i in self._buffers:
            return self._buffers[i]
        if not 0 <= i < len(self.gltf.buffers):
            raise FileFormatError(self.path, f"buffer {i} does not exist ({len(self.gltf.buffers)} buffers)")
        buf = self.gltf.buffers[i]
        uri = buf.uri
        try:
            if uri is None:
                data = self.gltf.binary_blob()
                if data is None:
                    raise FileFormatError(self.path, f"buffer {i} has no uri and the file has no binary chunk")
            elif uri.startswith("data:"):
                data = base64.b64decode(uri.split(",", 1)[1])
            else:
                data = (self.path.parent / unquote(uri)).read_bytes()
        except FileFormatError:
            raise
        except Exception as exc:
            raise FileFormatError(self.path, f"cannot read buffer {i} ({(uri or '')[:60]!r}): {exc}") from exc
        data = bytes(data)
        if buf.byteLength and len(data) < buf.byteLength:
            raise FileFormatError(self.path, f"buffer {i} holds {len(data)} bytes, the file declares {buf.byteLength}")
        self._buffers[i] = data
        return data

    def accessor(self, index: int) -> np.ndarray:
        return read_accessor(self, index)


def read_accessor(doc, index: int) -> np.ndarray:
    """The data of accessor ``index`` as a ``(count, components)`` numpy array.

    Honours ``byteOffset`` (view and accessor), ``byteStride``, ``componentType``, ``normalized``
    (integers are mapped to floats as the specification says) and sparse accessors. Float and
    normalised data come back as float64, other integers as int64. ``doc`` is a loaded document (from
    this module) or a ``(pygltflib.GLTF2, path)`` pair.
    """
    if isinstance(doc, tuple):
        doc = _Doc(doc[0], Path(doc[1]))
    g = doc.gltf
    if not 0 <= index < len(g.accessors):
        raise FileFormatError(doc.path, f"accessor {index} does not exist ({len(g.accessors)} accessors)")
    a = g.accessors[index]
    if a.componentType not in _DTYPES or a.type not in _NCOMP:
        raise FileFormatError(doc.path, f"accessor {index}: unsupported componentType {a.componentType} "
                                        f"/ type {a.type}")
    dt = np.dtype(_DTYPES[a.componentType]).newbyteorder("<")
    n = _NCOMP[a.type]
    if a.type in ("MAT2", "MAT3") and dt.itemsize < 4:
        raise FileFormatError(doc.path, f"accessor {index}: padded {a.type} of {dt} is not supported")
    count = int(a.count)
    if a.bufferView is None:
        arr = np.zeros((count, n), dtype=dt)
    else:
        arr = _read_view(doc, a.bufferView, a.byteOffset or 0, count, n, dt, f"accessor {index}")
    if a.sparse is not None and a.sparse.count:
        sp = a.sparse
        idt = np.dtype(_DTYPES[sp.indices.componentType]).newbyteorder("<")
        idx = _read_view(doc, sp.indices.bufferView, sp.indices.byteOffset or 0, sp.count, 1, idt,
                         f"accessor {index} sparse indices")[:, 0].astype(np.int64)
        vals = _read_view(doc, sp.values.bufferView, sp.values.byteOffset or 0, sp.count, n, dt,
                          f"accessor {index} sparse values")
        if idx.size and (idx.min() < 0 or idx.max() >= count):
            raise FileFormatError(doc.path, f"accessor {index}: sparse indices outside 0..{count - 1}")
        arr = arr.copy()
        arr[idx] = vals
    if dt.kind == "f":
        return arr.astype(np.float64)
    if a.normalized:
        x = arr.astype(np.float64) / _NORM_DIV[a.componentType]
        return np.maximum(x, -1.0) if dt.kind == "i" else x
    return arr.astype(np.int64)


def _read_view(doc, view_index: int, offset: int, count: int, n: int, dt: np.dtype, what: str) -> np.ndarray:
    g = doc.gltf
    if not 0 <= view_index < len(g.bufferViews):
        raise FileFormatError(doc.path, f"{what}: bufferView {view_index} does not exist")
    bv = g.bufferViews[view_index]
    data = doc.buffer(bv.buffer)
    elem = dt.itemsize * n
    stride = bv.byteStride or elem
    start = (bv.byteOffset or 0) + offset
    need = start + (stride * (count - 1) + elem if count else 0)
    end = (bv.byteOffset or 0) + bv.byteLength
    if count and (need > end or end > len(data)):
        raise FileFormatError(doc.path, f"{what}: needs bytes {start}..{need} but bufferView {view_index} "
                                        f"ends at {end} (buffer of {len(data)} bytes)")
    if not count:
        return np.zeros((0, n), dtype=dt)
    return np.ndarray((count, n), dtype=dt, buffer=data, offset=start, strides=(stride, dt.itemsize)).copy()


# ----------------------------------------------------------------------------------------------
# rig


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
    unit = 1.0 if extent > CM_THRESHOLD else UNIT_SCALE
    rest_cm = rigid_cm(rest, unit)
    names = [doc.name(n) for n in joint_nodes]
    info = {
        "unit_scale": unit, "extent_file_units": extent, "skins": skins_info, "joint_nodes": joint_nodes,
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
        applied after the node transforms: 100 or 1), ``extent_file_units``, ``skins`` (per skin: name,
        joint count, mesh nodes using it and ``bind_space``: ``"mesh"`` or ``"world"``, see the module
        notes), ``joint_nodes`` and ``shared_joint_bind_mismatch_cm`` (how far the bind positions of a
        joint shared by several skins disagree).

    Raises:
        FileFormatError: unreadable file or no skin.
    """
    doc = _load(path)
    data = _rig_data(doc)
    return data.rig, data.info


# ----------------------------------------------------------------------------------------------
# character


@dataclass
class GltfSkin:
    """A file's skinned mesh before mapping: rest vertices (cm, world), faces and (V, J) rig weights."""

    rig: SourceRig
    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    info: dict = field(default_factory=dict)


def _triangles(prim, doc: _Doc, nverts: int, where: str):
    mode = 4 if prim.mode is None else int(prim.mode)
    if prim.indices is not None:
        idx = doc.accessor(prim.indices)[:, 0]
    else:
        idx = np.arange(nverts, dtype=np.int64)
    if idx.size and (idx.min() < 0 or idx.max() >= nverts):
        raise FileFormatError(doc.path, f"{where}: indices outside 0..{nverts - 1}")
    if mode == 4:
        if idx.size % 3:
            raise FileFormatError(doc.path, f"{where}: {idx.size} triangle indices, not a multiple of 3")
        return idx.reshape(-1, 3)
    if mode == 5:  # strip: alternate the winding
        k = np.arange(max(0, idx.size - 2))
        tri = np.stack([idx[k], idx[k + 1], idx[k + 2]], 1)
        tri[1::2] = tri[1::2][:, [1, 0, 2]]
        return tri
    if mode == 6:  # fan
        k = np.arange(1, max(1, idx.size - 1))
        return np.stack([np.full_like(k, idx[0]), idx[k], idx[k + 1]], 1) if idx.size >= 3 else np.zeros((0, 3), int)
    return None


def read_gltf_skin(path) -> GltfSkin:
    """All skinned triangle primitives of the scene merged into one mesh over the merged rig.

    Vertices are put in the bind pose world frame (cm), weights are scattered into ``(V, J)`` over
    the rig's joints and renormalised to sum 1 (a warning says how far off the sums were). Non-triangle
    primitives and meshes without a skin are skipped with a warning.
    """
    doc = _load(path)
    return _read_skin(doc)


def _read_skin(doc: _Doc) -> GltfSkin:
    g, path = doc.gltf, doc.path
    mesh_nodes = _mesh_nodes(doc)
    skinned = [m for m in mesh_nodes if g.nodes[m].skin is not None]
    if not g.skins or not skinned:
        found = [f"{doc.name(m)} (mesh {g.nodes[m].mesh})" for m in mesh_nodes]
        raise FileFormatError(path, "has no skinned mesh (no 'skins' / no mesh node with a skin); "
                                    f"mesh nodes found: {found or 'none'}. A character needs a mesh bound to a "
                                    "skeleton")
    data = _rig_data(doc)
    J = len(data.rig.names)
    unskinned = [doc.name(m) for m in mesh_nodes if g.nodes[m].skin is None]
    if unskinned:
        warnings.warn(f"{path}: skipping mesh nodes without a skin: {unskinned}", stacklevel=3)
    verts, faces, weights, skipped = [], [], [], []
    offset = 0
    for m in skinned:
        node = g.nodes[m]
        s = int(node.skin)
        if not 0 <= s < len(g.skins):
            raise FileFormatError(path, f"node {m} ({doc.name(m)!r}) uses skin {s}; the file has {len(g.skins)}")
        M = data.skin_space[s]  # the first user's space: skinning then reproduces the file's exactly
        rows = data.skin_rows[s]
        mesh = g.meshes[node.mesh]
        for k, prim in enumerate(mesh.primitives):
            where = f"mesh {node.mesh} ({mesh.name!r}) primitive {k}"
            if prim.extensions and any(e in prim.extensions for e in _UNSUPPORTED_EXT):
                raise FileFormatError(path, f"{where} is compressed ({list(prim.extensions)}); not supported")
            attrs = prim.attributes
            if attrs.POSITION is None:
                skipped.append(f"{where} (no POSITION)")
                continue
            pos = doc.accessor(attrs.POSITION)
            tri = _triangles(prim, doc, len(pos), where)
            if tri is None:
                skipped.append(f"{where} (mode {prim.mode}: not triangles)")
                continue
            w = np.zeros((len(pos), J))
            for n in range(8):
                ja, wa = getattr(attrs, f"JOINTS_{n}", None), getattr(attrs, f"WEIGHTS_{n}", None)
                if ja is None or wa is None:
                    if n == 0:
                        raise FileFormatError(path, f"{where} is on a skinned node but has no JOINTS_0/WEIGHTS_0")
                    break
                jj, ww = doc.accessor(ja), doc.accessor(wa)
                if jj.shape != ww.shape or len(jj) != len(pos):
                    raise FileFormatError(path, f"{where}: JOINTS_{n} {jj.shape} / WEIGHTS_{n} {ww.shape} do not "
                                                f"match {len(pos)} vertices")
                used = ww != 0
                if (jj[used] < 0).any() or (jj[used] >= len(rows)).any():
                    raise FileFormatError(path, f"{where}: JOINTS_{n} indices outside the skin's "
                                                f"{len(rows)} joints")
                jj = np.where(used, jj, 0)
                vi = np.repeat(np.arange(len(pos)), jj.shape[1])
                np.add.at(w, (vi, rows[jj.reshape(-1)]), ww.reshape(-1))
            verts.append((pos @ M[:3, :3].T + M[:3, 3]) * data.unit)
            faces.append(tri + offset)
            weights.append(w)
            offset += len(pos)
    if skipped:
        warnings.warn(f"{path}: skipped primitives: {skipped}", stacklevel=3)
    if not verts:
        raise FileFormatError(path, f"has no skinned triangle mesh; skipped: {skipped}")
    V = np.concatenate(verts)
    F = np.concatenate(faces).astype(np.int64)
    W = np.concatenate(weights)
    sums = W.sum(1)
    info = dict(data.info)
    info.update(weight_sum_min=float(sums.min()), weight_sum_max=float(sums.max()))
    zero = sums <= 1e-8
    if zero.any():  # unweighted vertices follow the nearest joint
        d = np.linalg.norm(V[zero, None, :] - data.rig.rest_global[None, :, :3, 3], axis=-1)
        W[np.flatnonzero(zero), d.argmin(1)] = 1.0
        sums = W.sum(1)
    if np.abs(sums - 1).max() > 1e-3 or zero.any():
        msg = (f"{path}: skin weight sums range {info['weight_sum_min']:.4f}..{info['weight_sum_max']:.4f} "
               f"(min sum {info['weight_sum_min']:.4f}); renormalised to 1")
        if zero.any():
            msg += f"; {int(zero.sum())} unweighted vertices bound to their nearest joint"
        warnings.warn(msg, stacklevel=3)
    W = W / sums[:, None]
    return GltfSkin(data.rig, V, F, W, info)


def read_gltf_character(path, mapping=None, name: str | None = None) -> Character:
    """A skinned glTF/GLB character mapped to the canonical skeleton (cm, Y up, bind pose).

    Args:
        path: ``.glb`` or ``.gltf`` (embedded, base64 or external buffers).
        mapping: optional ``{canonical: rig_name}`` dict or mapping file.
        name: character name (default: the file stem).

    Raises:
        FileFormatError: unreadable file, or no skinned mesh.
        JointMappingError: the rig cannot be mapped onto the canonical 22 joints.
    """
    path = Path(path)
    skin = _read_skin(_load(path))
    rig = skin.rig
    jmap = map_joints(rig.names, rig.parents, mapping, where=str(path))
    folded = fold_weights(skin.weights, jmap)
    folded /= folded.sum(1, keepdims=True)
    skeleton = canonical_skeleton_from_rig(rig, jmap)
    return Character(
        name=name or path.stem, vertices=skin.vertices, faces=skin.faces, skeleton=skeleton, weights=folded,
        forward=facing_direction(skeleton.rest_positions.double().numpy()), rig=rig, joint_map=jmap,
        source=str(path),
    )


def facing_direction(rest_positions: np.ndarray) -> np.ndarray:
    """Horizontal facing direction of a canonical rest pose: ``left × up`` (+Z for Mixamo, -Z for Soldier.glb).

    ``left`` is the mean of LeftUpLeg/LeftArm minus RightUpLeg/RightArm (Y up, right handed); falls back
    to +Z when it is vertical or zero.
    """
    from ..skeleton import JOINT_INDEX

    p = np.asarray(rest_positions, dtype=np.float64)
    left = (p[JOINT_INDEX["LeftUpLeg"]] + p[JOINT_INDEX["LeftArm"]] - p[JOINT_INDEX["RightUpLeg"]]
            - p[JOINT_INDEX["RightArm"]])
    f = np.cross(left, [0.0, 1.0, 0.0])
    f[1] = 0.0
    n = np.linalg.norm(f)
    return f / n if n > 1e-6 else np.array([0.0, 0.0, 1.0])


# ----------------------------------------------------------------------------------------------
# animation


def _anim_name(anim, i: int) -> str:
    return anim.name if anim.name else f"animation_{i}"


def _anim_range(doc: _Doc, anim) -> tuple[float, float, int]:
    t0, t1, keys = np.inf, -np.inf, 0
    for ch in anim.channels:
        smp = anim.samplers[ch.sampler]
        t = doc.accessor(smp.input)[:, 0]
        if t.size:
            t0, t1, keys = min(t0, float(t.min())), max(t1, float(t.max())), max(keys, int(t.size))
    if not np.isfinite(t0):
        t0 = t1 = 0.0
    return t0, t1, keys


def list_gltf_animations(path) -> list[tuple[str, float, int]]:
    """``(name, duration_s, num_keys)`` of every animation of the file (num_keys: the most keys of a channel)."""
    doc = _load(path)
    out = []
    for i, anim in enumerate(doc.gltf.animations or []):
        t0, t1, keys = _anim_range(doc, anim)
        out.append((_anim_name(anim, i), t1 - t0, keys))
    return out


def _pick_animation(doc: _Doc, animation) -> int:
    anims = doc.gltf.animations or []
    if not anims:
        raise FileFormatError(doc.path, "has no animations")
    names = [_anim_name(a, i) for i, a in enumerate(anims)]
    if animation is None:
        return 0
    if isinstance(animation, (int, np.integer)) and not isinstance(animation, bool):
        if -len(anims) <= animation < len(anims):
            return int(animation) % len(anims)
        raise FileFormatError(doc.path, f"animation index {animation} out of range; animations: {names}")
    if animation in names:
        return names.index(animation)
    raise FileFormatError(doc.path, f"no animation named {animation!r}; animations: {names}")


def _sample_sampler(doc: _Doc, smp, times: np.ndarray, path: str, where: str) -> np.ndarray:
    inp = doc.accessor(smp.input)[:, 0]
    out = doc.accessor(smp.output)
    interp = (smp.interpolation or "LINEAR").upper()
    K = inp.size
    cubic = interp == "CUBICSPLINE"
    if K == 0 or out.shape[0] != K * (3 if cubic else 1):
        raise FileFormatError(doc.path, f"{where}: {K} key times and {out.shape[0]} output values "
                                        f"do not match ({interp})")
    if cubic:
        a, v, b = out[0::3], out[1::3], out[2::3]  # in-tangent, value, out-tangent
    else:
        v = out
    if K == 1:
        return np.repeat(v[:1], len(times), 0)
    if interp == "STEP":
        k = np.clip(np.searchsorted(inp, times, side="right") - 1, 0, K - 1)
        return v[k]
    i = np.clip(np.searchsorted(inp, times, side="right") - 1, 0, K - 2)
    dt = inp[i + 1] - inp[i]
    u = np.clip((times - inp[i]) / np.where(dt > 0, dt, 1.0), 0.0, 1.0)
    if interp == "LINEAR":
        if path == "rotation":
            return slerp(v[i], v[i + 1], u)
        return v[i] * (1 - u[:, None]) + v[i + 1] * u[:, None]
    if cubic:
        u2, u3 = u * u, u * u * u
        h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
        res = (h00[:, None] * v[i] + (h10 * dt)[:, None] * b[i] + h01[:, None] * v[i + 1]
               + (h11 * dt)[:, None] * a[i + 1])
        if path == "rotation":
            res /= np.clip(np.linalg.norm(res, axis=1, keepdims=True), 1e-12, None)
        return res
    raise FileFormatError(doc.path, f"{where}: unknown interpolation {interp!r} (LINEAR, STEP, CUBICSPLINE)")


def _sample(doc: _Doc, a: int, fps: float):
    """Sample frame times and world transforms (T, N, 4, 4) of all nodes (file units)."""
    anim = doc.gltf.animations[a]
    t0, t1, _ = _anim_range(doc, anim)
    T = int(np.floor((t1 - t0) * fps + 1e-6)) + 1
    times = t0 + np.arange(T) / fps
    N = len(doc.gltf.nodes)
    channels: dict[int, dict[str, np.ndarray]] = {}
    for c, ch in enumerate(anim.channels):
        tgt = ch.target
        if tgt is None or tgt.node is None or tgt.path not in ("translation", "rotation", "scale"):
            continue  # morph weights and extension targets (KHR_animation_pointer) are not used
        if not 0 <= tgt.node < N or not 0 <= ch.sampler < len(anim.samplers):
            raise FileFormatError(doc.path, f"animation {a} channel {c}: node {tgt.node} / sampler {ch.sampler} "
                                            "does not exist")
        where = f"animation {_anim_name(anim, a)!r} channel {c} ({doc.name(tgt.node)}.{tgt.path})"
        val = _sample_sampler(doc, anim.samplers[ch.sampler], times, tgt.path, where)
        need = 4 if tgt.path == "rotation" else 3
        if val.shape[1] != need:
            raise FileFormatError(doc.path, f"{where}: {val.shape[1]} components, expected {need}")
        channels.setdefault(int(tgt.node), {})[tgt.path] = val
    local = np.broadcast_to(doc.rest_local, (T, N, 4, 4)).copy()
    for n, chs in channels.items():
        t, q, s = doc.node_trs(n)
        local[:, n] = trs_matrix(chs.get("translation", t[None]), chs.get("rotation", q[None]),
                                 chs.get("scale", s[None]))
    return times, doc.worlds(local)


def sample_gltf_animation(path, animation=None, fps: float = 30.0):
    """Sample an animation: ``(times (T,), world (T, N, 4, 4))`` of *all* nodes, in file units.

    This is the file's own pose (what a viewer shows); glTF joint matrices are ``world[:, joint] @ IBM``.
    """
    doc = _load(path)
    return _sample(doc, _pick_animation(doc, animation), float(fps))


def read_gltf_motion(path, mapping=None, fps: float = 30.0, animation=None) -> Motion:
    """An animation of a skinned glTF/GLB as a canonical :class:`Motion` (cm, Y up).

    The animation (name or index; default the first) is sampled at ``fps`` from its first to its last
    key; world transforms of the joints (every ancestor node's transform included) are converted to cm
    as the rig is (see the module notes) and then to canonical rotations relative to the bind pose.
    ``motion.skeleton``, ``motion.rig`` and ``motion.joint_map`` are set.

    Raises:
        FileFormatError: unreadable file, no skin, no animations or an unknown animation.
        JointMappingError: the rig cannot be mapped.
    """
    path = Path(path)
    doc = _load(path)
    if not doc.gltf.animations:
        raise FileFormatError(path, "has no animations (no 'animations' in the file)")
    fps = float(fps)
    if not fps > 0:
        raise FileFormatError(path, f"fps must be positive, got {fps}")
    a = _pick_animation(doc, animation)
    data = _rig_data(doc)
    rig = data.rig
    jmap = map_joints(rig.names, rig.parents, mapping, where=str(path))
    _, world = _sample(doc, a, fps)
    glob = rigid_cm(world[:, data.joint_nodes], data.unit)
    rot, root = canonical_pose_from_globals(glob, rig, jmap)
    motion = Motion(root, rot, fps, name=_anim_name(doc.gltf.animations[a], a), source=str(path))
    motion.skeleton = canonical_skeleton_from_rig(rig, jmap)
    motion.rig = rig
    motion.joint_map = jmap
    return motion
