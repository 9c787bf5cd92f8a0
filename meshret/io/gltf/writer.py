"""Writer of animated GLB files: a :class:`~meshret.character.Character` playing a canonical motion.

The file opens in three.js, Blender and the usual glTF viewers: one mesh (``POSITION``, ``NORMAL``,
``indices``), one skin, one animation (``LINEAR`` translation and rotation channels, key times
``frame / fps``). Everything is written in metres (cm / 100) without scale nodes, Y up, so viewers
show a person-sized figure and :mod:`meshret.io.gltf`'s unit rule (largest extent < 20 units: metres)
reads it back in centimetres exactly.

Which skeleton is written
    * the character's own rig when it has one (``character.rig`` and ``character.joint_map``, as the
      glTF, BVH and npz readers set them): every rig joint is a node, canonical joints are driven by
      :func:`~meshret.io.rig.rig_locals_from_canonical` and every other joint (fingers, end sites)
      stays at its rest local transform. The canonical skin weights go to the rig joint each canonical
      joint maps to (a virtual canonical joint's weight goes to its nearest mapped ancestor);
    * otherwise the canonical 22 joints, world aligned at rest (from ``character.skeleton``), with
      ``character.weights``.

Per vertex the four largest weights are kept and renormalised (glTF ``JOINTS_0``/``WEIGHTS_0``).
Inverse bind matrices are the inverses of the rest world transforms. The root joints get a
translation channel; any other joint whose local translation changes over the clip gets one too.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...atomic import atomic_write
from ...errors import FileFormatError, InvalidValueError
from ...rotations import continuous_quaternions_np, matrix_to_quaternion_np, nearest_rotation_np
from ...skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS
from ..rig import rig_facing, rig_locals_from_canonical

__all__ = ["write_gltf_animation", "M_PER_CM"]

#: Metres per centimetre: the writer's unit conversion.
M_PER_CM = 0.01

_FLOAT, _UINT, _USHORT, _UBYTE = 5126, 5125, 5123, 5121
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def _canonical_rig_weights(weights: np.ndarray, jmap, J: int) -> np.ndarray:
    """(V, 22) canonical weights -> (V, J) weights on the rig joints the canonical joints map to."""
    out = np.zeros((weights.shape[0], J))
    for c in range(len(CANONICAL_JOINTS)):
        a = c
        while jmap.source[a] is None:
            a = CANONICAL_PARENTS[a]
        out[:, jmap.source[a]] += weights[:, c]
    return out


def _top4(weights: np.ndarray):
    """Indices and renormalised values of the 4 largest weights per vertex."""
    k = min(4, weights.shape[1])
    idx = np.argsort(-weights, axis=1, kind="stable")[:, :k]
    val = np.take_along_axis(weights, idx, 1)
    val = np.clip(val, 0.0, None)
    s = val.sum(1, keepdims=True)
    val = np.where(s > 0, val / np.where(s > 0, s, 1.0), np.eye(1, k))
    idx = np.where(val > 0, idx, 0)
    if k < 4:
        idx = np.pad(idx, ((0, 0), (0, 4 - k)))
        val = np.pad(val, ((0, 0), (0, 4 - k)))
    return idx, val


def _vertex_normals(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    n = np.zeros_like(v)
    if len(f):
        fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
        for k in range(3):
            np.add.at(n, f[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 1e-20, n / np.where(ln > 1e-20, ln, 1.0), np.array([0.0, 1.0, 0.0]))


class _Blob:
    """Accumulates buffer views and accessors in one binary buffer."""

    def __init__(self, gltf):
        self.gltf = gltf
        self.data = bytearray()

    def add(self, arr: np.ndarray, type_: str, component: int, target=None, minmax=False, name=None) -> int:
        import pygltflib

        arr = np.ascontiguousarray(arr)
        while len(self.data) % 4:
            self.data.append(0)
        offset = len(self.data)
        raw = arr.tobytes()
        self.data.extend(raw)
        view = pygltflib.BufferView(buffer=0, byteOffset=offset, byteLength=len(raw), target=target)
        self.gltf.bufferViews.append(view)
        count = arr.shape[0]
        acc = pygltflib.Accessor(bufferView=len(self.gltf.bufferViews) - 1, byteOffset=0, componentType=component,
                                 count=int(count), type=type_, name=name)
        if minmax:
            flat = arr.reshape(count, -1)
            acc.min = [float(x) for x in flat.min(0)]
            acc.max = [float(x) for x in flat.max(0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def write_gltf_animation(path, character, motion, *, name: str | None = None) -> Path:
    """Write an animated GLB of ``character`` playing the canonical ``motion``.

    Args:
        path: output ``.glb`` file; it is written atomically (a temporary file in the same folder, then
            ``os.replace``), so a failed write leaves no partial file.
        character: the skinned character (cm); its own rig is used when it carries one.
        motion: a canonical motion (22 joints, cm) of the character's skeleton.
        name: animation name (default ``motion.name``).

    Returns:
        The path written.

    Raises:
        FileFormatError: the output folder does not exist or the suffix is not ``.glb``.
        InvalidValueError: the motion is not on the canonical 22 joints.
    """
    import pygltflib

    path = Path(path)
    if not path.parent.is_dir():
        raise FileFormatError(path.parent, f"output folder does not exist (writing {path.name}); nothing written")
    if path.suffix.lower() != ".glb":
        raise FileFormatError(path, f"unsupported output extension {path.suffix!r}; write a .glb file")
    if list(motion.joint_names) != list(CANONICAL_JOINTS):
        raise InvalidValueError(f"{motion.source or motion.name}: write_gltf_animation needs a canonical 22-joint "
                                f"motion, got joints {list(motion.joint_names)}")
    rotations = motion.matrices().detach().double().cpu().numpy()
    root = motion.root.detach().double().cpu().numpy()
    T = rotations.shape[0]
    offsets = character.skeleton.offsets.detach().double().cpu().numpy()
    weights_c = character.weights.detach().double().cpu().numpy()
    rig, jmap = getattr(character, "rig", None), getattr(character, "joint_map", None)
    if rig is not None and jmap is not None and len(jmap.rig_names) == len(rig.names):
        names, parents = list(rig.names), list(rig.parents)
        rest_global = np.asarray(rig.rest_global, dtype=np.float64)
        local = rig_locals_from_canonical(rotations, root, offsets, rig, jmap)
        rest_local = rig.rest_local
        weights = _canonical_rig_weights(weights_c, jmap, len(names))
        to_file = rig_facing(rig, jmap)
    else:
        names, parents = list(CANONICAL_JOINTS), list(CANONICAL_PARENTS)
        J = len(names)
        rest_pos = character.skeleton.rest_positions.detach().double().cpu().numpy()
        rest_global = np.tile(np.eye(4), (J, 1, 1))
        rest_global[:, :3, 3] = rest_pos
        rest_local = np.tile(np.eye(4), (J, 1, 1))
        rest_local[:, :3, 3] = offsets
        local = np.tile(np.eye(4), (T, J, 1, 1))
        local[:, :, :3, :3] = rotations
        local[:, :, :3, 3] = offsets
        local[:, 0, :3, 3] = root
        weights = weights_c
        to_file = np.eye(3)
    J = len(names)
    if not np.isfinite(local).all():
        raise InvalidValueError(f"{motion.source or motion.name}: the posed rig holds NaN or infinite values")

    verts = character.vertices.detach().double().cpu().numpy()
    verts = verts @ to_file.T  # the mesh in the rig's own frame (facing as the file did), as its bind matrices are
    faces = character.faces.detach().cpu().numpy().astype(np.uint32)
    normals = _vertex_normals(verts, faces.astype(np.int64))
    jidx, jw = _top4(weights)

    gltf = pygltflib.GLTF2()
    gltf.asset = pygltflib.Asset(version="2.0", generator="meshret")
    blob = _Blob(gltf)
    pos_acc = blob.add((verts * M_PER_CM).astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER, minmax=True)
    nrm_acc = blob.add(normals.astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER)
    jt, jc = (np.uint8, _UBYTE) if J <= 256 else (np.uint16, _USHORT)
    j_acc = blob.add(jidx.astype(jt), "VEC4", jc, _ARRAY_BUFFER)
    w_acc = blob.add(jw.astype(np.float32), "VEC4", _FLOAT, _ARRAY_BUFFER)
    idx_acc = blob.add(faces.reshape(-1, 1), "SCALAR", _UINT, _ELEMENT_ARRAY_BUFFER, minmax=True)
    ibm = np.linalg.inv(rest_global)
    ibm[:, :3, 3] *= M_PER_CM  # inverse of [R | t·0.01] is [Rᵀ | -Rᵀ t · 0.01]
    ibm_acc = blob.add(ibm.transpose(0, 2, 1).reshape(J, 16).astype(np.float32), "MAT4", _FLOAT)

    gltf.materials.append(pygltflib.Material(
        name="skin", doubleSided=True,
        pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(baseColorFactor=[0.8, 0.8, 0.8, 1.0], metallicFactor=0.0,
                                                            roughnessFactor=0.8)))
    prim = pygltflib.Primitive(
        attributes=pygltflib.Attributes(POSITION=pos_acc, NORMAL=nrm_acc, JOINTS_0=j_acc, WEIGHTS_0=w_acc),
        indices=idx_acc, mode=4, material=0)
    gltf.meshes.append(pygltflib.Mesh(name=character.name or "character", primitives=[prim]))

    # node 0: the skinned mesh (identity transform); nodes 1..J: the joints
    gltf.nodes.append(pygltflib.Node(name=character.name or "character", mesh=0, skin=0))
    children = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j + 1)
    for j in range(J):
        t = rest_local[j, :3, 3] * M_PER_CM
        q = matrix_to_quaternion_np(rest_local[j, :3, :3])
        gltf.nodes.append(pygltflib.Node(name=names[j], translation=[float(x) for x in t],
                                         rotation=[float(x) for x in q], children=children[j] or None))
    roots = [j for j, p in enumerate(parents) if p < 0]
    gltf.skins.append(pygltflib.Skin(name="skeleton", joints=list(range(1, J + 1)), inverseBindMatrices=ibm_acc,
                                     skeleton=roots[0] + 1 if len(roots) == 1 else None))
    gltf.scenes.append(pygltflib.Scene(name=character.name or "scene", nodes=[0] + [r + 1 for r in roots]))
    gltf.scene = 0

    fps = float(motion.fps)
    times = (np.arange(T) / fps).astype(np.float32)
    t_acc = blob.add(times.reshape(-1, 1), "SCALAR", _FLOAT, minmax=True)
    samplers, channels = [], []

    def channel(node, path_, values, type_):
        acc = blob.add(values.astype(np.float32), type_, _FLOAT)
        samplers.append(pygltflib.AnimationSampler(input=t_acc, output=acc, interpolation="LINEAR"))
        channels.append(pygltflib.AnimationChannel(sampler=len(samplers) - 1,
                                                   target=pygltflib.AnimationChannelTarget(node=node, path=path_)))

    trans = local[:, :, :3, 3]
    for j in range(J):
        moving = np.abs(trans[:, j] - rest_local[j, :3, 3]).max() > 1e-4  # cm
        if parents[j] < 0 or moving:
            channel(j + 1, "translation", trans[:, j] * M_PER_CM, "VEC3")
        channel(j + 1, "rotation", continuous_quaternions_np(nearest_rotation_np(local[:, j, :3, :3])), "VEC4")
    gltf.animations.append(pygltflib.Animation(name=name or motion.name or "motion", samplers=samplers,
                                               channels=channels))

    while len(blob.data) % 4:
        blob.data.append(0)
    gltf.buffers.append(pygltflib.Buffer(byteLength=len(blob.data)))
    gltf.set_binary_blob(bytes(blob.data))
    data = b"".join(gltf.save_to_bytes())

    def write(tmp):
        tmp.write_bytes(data)
        _validate(str(tmp), J, len(verts), len(channels), path)  # read back before it replaces anything

    return atomic_write(path, write)


def _validate(tmp, J: int, V: int, n_channels: int, path: Path) -> None:
    """Read the file back with pygltflib and check what was written."""
    import pygltflib

    try:
        g = pygltflib.GLTF2.load_binary(tmp)
    except Exception as exc:
        raise FileFormatError(path, f"the GLB written does not read back ({exc}); nothing written") from exc
    ok = (g is not None and len(g.skins) == 1 and len(g.skins[0].joints) == J and len(g.animations) == 1
          and len(g.animations[0].channels) == n_channels
          and g.accessors[g.meshes[0].primitives[0].attributes.POSITION].count == V
          and g.binary_blob() is not None and len(g.binary_blob()) == g.buffers[0].byteLength)
    if not ok:
        raise FileFormatError(path, "the GLB written does not read back as written; nothing written")
