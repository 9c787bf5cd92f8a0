"""The glTF document: parsing (pygltflib), buffers, the node tree and its rest transforms, a small cache."""

from __future__ import annotations

import base64
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from ...errors import FileFormatError
from .accessors import accessor_array
from .transforms import decompose_trs, trs_matrix

_UNSUPPORTED_EXT = ("KHR_draco_mesh_compression", "EXT_meshopt_compression", "KHR_meshopt_compression")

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
        return accessor_array(self, index)


def read_accessor(doc, index: int) -> np.ndarray:
    """The data of accessor ``index`` as a ``(count, components)`` numpy array.

    Honours ``byteOffset`` (view and accessor), ``byteStride``, ``componentType``, ``normalized``
    (integers are mapped to floats as the specification says) and sparse accessors. Float and
    normalised data come back as float64, other integers as int64. ``doc`` is a loaded document (from
    this package) or a ``(pygltflib.GLTF2, path)`` pair.
    """
    if isinstance(doc, tuple):
        doc = _Doc(doc[0], Path(doc[1]))
    return accessor_array(doc, index)
