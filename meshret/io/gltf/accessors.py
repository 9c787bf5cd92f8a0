"""glTF accessors: typed, strided, normalised and sparse views of a document's binary buffers."""

from __future__ import annotations

import numpy as np

from ...errors import FileFormatError

_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORM_DIV = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0, 5125: 4294967295.0}
_NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


def accessor_array(doc, index: int) -> np.ndarray:
    """Accessor ``index`` of a loaded document (``gltf``, ``path``, ``buffer(i)``) as a (count, components) array.

    See :func:`meshret.io.gltf.document.read_accessor` for what is honoured and the dtypes returned.
    """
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

