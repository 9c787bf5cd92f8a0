"""BVH (Biovision Hierarchy) reader and writer.

The parser is hand written (a line-aware tokenizer for the ``HIERARCHY`` section and a vectorised
numeric read of the ``MOTION`` section): no well-kept BVH package on PyPI handles every variant this
project meets (any channel order, 3 or 6 channels per joint, 6 channels on every joint as the Bandai
Namco files have, several roots, ``End Site`` blocks kept for writing) *and* reports malformed files
by line, so we keep our own.

Conventions (the ones Blender, MotionBuilder and the CMU/Mixamo/Bandai exports use):

* the local transform of a joint is ``T · R``; ``T`` is the joint's position channels when it has
  any (absolute local position, each missing axis taken from ``OFFSET``), otherwise its ``OFFSET``;
* ``R`` is the product of the rotation channels *in the order written*, intrinsic: for
  ``Zrotation Xrotation Yrotation`` it is ``Rz · Rx · Ry``; angles are in degrees;
* the rest pose of the file is every angle zero, joints at the cumulative ``OFFSET`` s.

Public functions: :func:`parse_bvh`, :func:`bvh_local_transforms`, :func:`read_bvh`,
:func:`read_bvh_motion`, :func:`write_bvh`, :func:`write_bvh_motion`.

Modules: :mod:`.data` (the file's contents, :class:`BvhData`), :mod:`.parser` (text to
:class:`BvhData`), :mod:`.reader` (to a rig, world transforms and a canonical motion), :mod:`.writer`
(a rig's local transforms back to text). Euler angles go through :mod:`meshret.rotations`.
"""

from __future__ import annotations

from .data import CHANNEL_NAMES, BvhData, fps_from_frame_time
from .parser import parse_bvh
from .reader import bvh_local_transforms, read_bvh, read_bvh_motion
from .writer import DEFAULT_JOINT_CHANNELS, DEFAULT_ROOT_CHANNELS, write_bvh, write_bvh_motion

__all__ = [
    "BvhData", "CHANNEL_NAMES", "DEFAULT_JOINT_CHANNELS", "DEFAULT_ROOT_CHANNELS", "bvh_local_transforms",
    "fps_from_frame_time", "parse_bvh", "read_bvh", "read_bvh_motion", "write_bvh", "write_bvh_motion",
]
