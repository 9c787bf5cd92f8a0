"""Files of the on-disk sensor cache and which of them this code no longer reads (``meshret data clean``).

The cache (:func:`~meshret.sensors.scs.cache_dir`: ``$MESHRET_CACHE`` or ``~/.cache/meshret/sensors``)
holds two kinds of ``torch.save`` file, each named by its cache key:

- sensor sets (:func:`~meshret.sensors.scs.extract_sensors`):
  ``{character digest}-{layout key}-{association key}-{scs.VERSION}.pt``,
  e.g. ``01ef9c1174b44dc6-paper-d1a6f146e2-t0.1nlsx-scs-2.pt``;
- body distance grids (:func:`~meshret.body_sdf.body_sdf`):
  ``bodysdf-{character digest}-{voxel:g}-{body_sdf.VERSION}.pt``, e.g. ``bodysdf-01ef9c1174b44dc6-1-2.pt``.

A change to either computation bumps its ``VERSION``, and the files named with the old one are never read
again: such a file is *stale*. Staleness is decided by that trailing version alone (a layout's or a
character's hash may be one still in use elsewhere). Every file is recomputed on demand from its
character (a few seconds each), so removing one, stale or current, is always safe: it costs that time on
next use. Anything else (another name, a subfolder, a write in progress ``.KEY.XXXX.pt``) is *foreign*
and never touched.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from . import body_sdf
from .sensors import scs


def _numbered(version) -> str:
    """A pattern for ``version`` with any number at its end: ``"scs-2"`` -> ``scs-\\d+``, ``2`` -> ``\\d+``."""
    text = str(version)
    return re.escape(text.rstrip("0123456789")) + r"\d+"


_DIGEST = r"[0-9a-f]{16}"
_PATTERNS = {
    # layout key: name-<10 hex>; association key: t<threshold:g><flags>
    "sensors": re.compile(rf"{_DIGEST}-.+-[0-9a-f]{{10}}-t[0-9.e+-]+[a-z]*-(?P<version>{_numbered(scs.VERSION)})\.pt"),
    "body_sdf": re.compile(rf"bodysdf-{_DIGEST}-[0-9.e+-]+-(?P<version>{_numbered(body_sdf.VERSION)})\.pt"),
}
_VERSIONS = {"sensors": str(scs.VERSION), "body_sdf": str(body_sdf.VERSION)}


@dataclass(frozen=True)
class CachedSensorFile:
    """One ``*.pt`` file of the sensor cache: ``kind`` is ``sensors`` (a sensor set), ``body_sdf`` (a body
    distance grid) or ``unknown``; ``status`` ``current`` (named with this code's version for its kind),
    ``stale`` (another version) or ``foreign`` (neither name); ``size`` bytes."""

    path: Path
    kind: str
    status: str
    size: int


def classify(name: str) -> tuple[str, str]:
    """(kind, status) of a file name of the sensor cache; see :class:`CachedSensorFile`."""
    for kind, pattern in _PATTERNS.items():
        m = pattern.fullmatch(name)
        if m:
            return kind, "current" if m["version"] == _VERSIONS[kind] else "stale"
    return "unknown", "foreign"


def cached_sensor_files(folder: Path) -> list[CachedSensorFile]:
    """The regular ``*.pt`` files directly in ``folder`` (links and subfolders left out), sorted by name,
    each classified; empty if ``folder`` is not a folder (nothing cached yet)."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    out = []
    for p in sorted(folder.glob("*.pt")):
        if p.is_file() and not p.is_symlink():
            out.append(CachedSensorFile(p, *classify(p.name), p.stat().st_size))
    return out
