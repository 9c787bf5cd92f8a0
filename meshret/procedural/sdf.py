"""Signed-distance primitives and smooth unions, vectorised with numpy.

Every primitive is a small record with an axis-aligned bounding box (:meth:`Primitive.bounds`) and
a distance function (:meth:`Primitive.sdf`) of ``(..., 3)`` points, negative inside. The distances
of the round cone and the rounded box are exact; the ellipsoid's is the usual first-order
approximation (exact on the surface, good near it), which is all marching cubes and the smooth
union need. :func:`smin` is the polynomial smooth minimum (Quilez), whose blend is confined to
where the two distances differ by less than ``k``.

:class:`GridField` holds one field on a regular grid and unions primitives into it only inside
their bounding boxes (padded by the clamp value ``band``): outside ``band`` the field is clamped,
which leaves the zero level set untouched as long as ``band`` exceeds the largest blend radius by a
margin. This is what makes a full body SDF cost a few tens of milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def smin(a, b, k):
    """Polynomial smooth minimum of ``a`` and ``b`` with blend radius ``k`` (> 0; scalar or array)."""
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def smin_banded(a, b, k, band: float):
    """:func:`smin` of two fields clamped at ``band``: where both are clamped the result stays ``band``.

    (Without this, repeated smooth unions of clamped plateaus would creep down by ``k / 4`` each.)
    """
    out = smin(a, b, k)
    return np.where((a >= band) & (b >= band), band, np.minimum(out, band))


def _dot(a, b):
    return (a * b).sum(-1)


@dataclass
class Primitive:
    """Base class; subclasses implement :meth:`sdf` and :meth:`bounds`."""

    def sdf(self, p: np.ndarray) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class RoundCone(Primitive):
    """A tapered capsule: the convex hull of the spheres (a, r1) and (b, r2). Exact distance."""

    a: np.ndarray
    b: np.ndarray
    r1: float
    r2: float

    def __post_init__(self) -> None:
        self.a = np.asarray(self.a, dtype=np.float64)
        self.b = np.asarray(self.b, dtype=np.float64)
        self.r1, self.r2 = float(self.r1), float(self.r2)

    def sdf(self, p):
        a, b, r1, r2 = self.a, self.b, self.r1, self.r2
        ba = b - a
        l2 = float(ba @ ba)
        if l2 < 1e-12:  # a sphere
            return np.linalg.norm(p - a, axis=-1) - max(r1, r2)
        rr = r1 - r2
        a2 = l2 - rr * rr
        il2 = 1.0 / l2
        pa = p - a
        y = _dot(pa, ba)
        z = y - l2
        x2 = _dot(*(2 * [pa * l2 - y[..., None] * ba]))
        y2 = y * y * l2
        z2 = z * z * l2
        k = np.sign(rr) * rr * rr * x2
        d_b = np.sqrt(x2 + z2) * il2 - r2
        d_a = np.sqrt(x2 + y2) * il2 - r1
        d_m = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - r1
        return np.where(np.sign(z) * a2 * z2 > k, d_b, np.where(np.sign(y) * a2 * y2 < k, d_a, d_m))

    def bounds(self):
        r = max(self.r1, self.r2)
        return np.minimum(self.a, self.b) - r, np.maximum(self.a, self.b) + r


@dataclass
class Ellipsoid(Primitive):
    """An axis-aligned ellipsoid with semi-axes ``radii`` (approximate distance, exact on the surface)."""

    center: np.ndarray
    radii: np.ndarray

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64)
        self.radii = np.asarray(self.radii, dtype=np.float64)

    def sdf(self, p):
        q = p - self.center
        k0 = np.linalg.norm(q / self.radii, axis=-1)
        k1 = np.linalg.norm(q / (self.radii * self.radii), axis=-1)
        return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)

    def bounds(self):
        return self.center - self.radii, self.center + self.radii


@dataclass
class RoundBox(Primitive):
    """An axis-aligned box with rounded edges (exact distance); ``half`` are the outer half extents."""

    center: np.ndarray
    half: np.ndarray
    rounding: float

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, dtype=np.float64)
        self.half = np.asarray(self.half, dtype=np.float64)
        self.rounding = float(min(self.rounding, 0.999 * float(self.half.min())))

    def sdf(self, p):
        q = np.abs(p - self.center) - (self.half - self.rounding)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
        inside = np.minimum(q.max(axis=-1), 0.0)
        return outside + inside - self.rounding

    def bounds(self):
        return self.center - self.half, self.center + self.half


@dataclass
class Loft(Primitive):
    """A vertical (Y) loft of elliptical cross-sections, flat-capped at both ends.

    The section at height ``y`` is centred on ``(0, y, cz(y))`` with half width ``a(y)`` along X and
    depths ``bf(y)`` in front (+Z) and ``bb(y)`` behind; the profiles are monotone cubic (PCHIP)
    interpolations of the control values given at ``ys`` (increasing). The distance is the 2D
    ellipse distance of the section (exact on the surface; scaled by the cosine of the profile slope
    off it), extruded between ``ys[0]`` and ``ys[-1]``.
    """

    ys: np.ndarray
    a: np.ndarray
    bf: np.ndarray
    bb: np.ndarray
    cz: np.ndarray

    def __post_init__(self) -> None:
        from scipy.interpolate import PchipInterpolator

        self.ys = np.asarray(self.ys, dtype=np.float64)
        vals = np.stack([np.asarray(v, dtype=np.float64) for v in (self.a, self.bf, self.bb, self.cz)], axis=1)
        # tabulated finely once; evaluation is then a linear interpolation of the table
        self._table_y = np.linspace(self.ys[0], self.ys[-1], 512)
        self._table = PchipInterpolator(self.ys, vals, axis=0)(self._table_y)
        fine = self._table
        self._lo = np.array([-fine[:, 0].max(), self.ys[0], (fine[:, 3] - fine[:, 2]).min()])
        self._hi = np.array([fine[:, 0].max(), self.ys[-1], (fine[:, 3] + fine[:, 1]).max()])

    def sdf(self, p):
        y = p[..., 1]
        a, bf, bb, cz = (np.interp(y, self._table_y, self._table[:, i]) for i in range(4))
        qx, qz = p[..., 0], p[..., 2] - cz
        b = np.where(qz > 0, bf, bb)
        k0 = np.sqrt((qx / a) ** 2 + (qz / b) ** 2)
        k1 = np.sqrt((qx / (a * a)) ** 2 + (qz / (b * b)) ** 2)
        d2 = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
        dy = np.maximum(self.ys[0] - y, y - self.ys[-1])
        return np.minimum(np.maximum(d2, dy), 0.0) + np.hypot(np.maximum(d2, 0.0), np.maximum(dy, 0.0))

    def bounds(self):
        return self._lo.copy(), self._hi.copy()


class GridField:
    """A scalar field on the regular grid ``origin + spacing * (i, j, k)``, clamped at ``band``.

    Args:
        origin: (3,) position of grid point (0, 0, 0).
        shape: grid size (nx, ny, nz).
        spacing: grid step.
        band: clamp value; every stored value is at most ``band``.
    """

    def __init__(self, origin, shape, spacing: float, band: float):
        self.origin = np.asarray(origin, dtype=np.float64)
        self.shape = tuple(int(s) for s in shape)
        self.spacing = float(spacing)
        self.band = float(band)
        self.values = np.full(self.shape, self.band, dtype=np.float64)
        self.axes = [self.origin[i] + self.spacing * np.arange(self.shape[i]) for i in range(3)]

    def _window(self, prim: Primitive):
        lo, hi = prim.bounds()
        lo = lo - self.band
        hi = hi + self.band
        i0 = np.clip(np.floor((lo - self.origin) / self.spacing).astype(int), 0, np.array(self.shape))
        i1 = np.clip(np.ceil((hi - self.origin) / self.spacing).astype(int) + 1, 0, np.array(self.shape))
        return tuple(slice(int(a), int(b)) for a, b in zip(i0, i1))

    def points(self, window) -> np.ndarray:
        """(nx', ny', nz', 3) positions of the grid points in a window of slices."""
        xs, ys, zs = (self.axes[i][window[i]] for i in range(3))
        X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
        return np.stack([X, Y, Z], axis=-1)

    def add(self, prim: Primitive, k: float = 0.0) -> "GridField":
        """Union the primitive into the field, smoothly with blend radius ``k`` (hard union when 0)."""
        win = self._window(prim)
        if any(s.stop <= s.start for s in win):
            return self
        d = np.minimum(prim.sdf(self.points(win)), self.band)
        cur = self.values[win]
        self.values[win] = np.minimum(cur, d) if k <= 0 else smin_banded(cur, d, k, self.band)
        return self


def group_sdf(prims, ks, points: np.ndarray) -> np.ndarray:
    """The same smooth union as :meth:`GridField.add` applied in order, at arbitrary points (no clamp)."""
    out = None
    for prim, k in zip(prims, ks):
        d = prim.sdf(points)
        out = d if out is None else (np.minimum(out, d) if k <= 0 else smin(out, d, k))
    return out
