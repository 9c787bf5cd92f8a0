"""The skinned mesh of a glTF file: every skinned triangle primitive merged over the merged rig."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from ...errors import FileFormatError
from ..rig import SourceRig
from .document import _UNSUPPORTED_EXT, _Doc, _load
from .rig import _mesh_nodes, _rig_data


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
