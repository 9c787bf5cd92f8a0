"""Contact highlights of a comparison: the Contact Error's sensor pairs, lost ones, per-frame scores.

A pair of a hand sensor ``k`` and a body sensor ``l`` (not on an arm) is a source contact where
``a = ‖s_k − s_l‖ / R_A`` is below :data:`~meshret.metrics.contact.CONTACT_RADII` (the source's arm
diameter); it is lost in the target where ``b − a >`` :data:`LOST_RADII`, ``b`` the same pair's
distance over the target's arm radius ``R_B``. The pairs are
:func:`meshret.metrics.contact.contact_distances`' own (both sensors valid on both characters).
"""

from __future__ import annotations

import numpy as np
import torch

from ..metrics.contact import CONTACT_RADII
from .frames import align_clips, as_clip

#: lost: the pair's distance grew by more than this many arm radii in the target
LOST_RADII = 0.5


_SPLITS: dict[str, object] = {}  # arm/body splits by character digest (highlights)


def _split(character):
    from ..metrics.penetration import split_body

    key = character.digest()
    if key not in _SPLITS:
        if len(_SPLITS) > 16:
            _SPLITS.clear()
        _SPLITS[key] = split_body(character.faces, character.parts, character.vertices)
    return _SPLITS[key]


def _sensor_set(character, layout):
    from ..sensors import extract_sensors

    return extract_sensors(character, layout)


def sensor_groups(sensor_set, layout="paper") -> tuple[torch.Tensor, torch.Tensor]:
    """Hand sensors (observers) and body sensors (targets, not on an arm) of a sensor set extracted
    with ``layout``, as the Contact Error metric picks them (by bone name in the layout's table)."""
    from ..sensors import as_layout
    from ..sensors.layouts import contact_sensor_groups

    return contact_sensor_groups(sensor_set.coords, sensor_set.part, as_layout(layout).bones)


def posed_sensor_points(character, sensor_set, R: torch.Tensor, root: torch.Tensor) -> torch.Tensor:
    """(T, S, 3) posed sensor positions of a clip (cm); invalid sensors sit at the origin."""
    from ..sensors import pose_sensors

    sk = character.skeleton
    with torch.no_grad():
        out = pose_sensors(sensor_set.as_tensor(), sensor_set.weights, R[None], root[None], sk.offsets, sk.parents)
    return out[0, :, :, 0]


def lost_contacts(src_pts: torch.Tensor, tgt_pts: torch.Tensor, observers, targets, valid: torch.Tensor,
                  radius_src: float, radius_tgt: float,
                  lost: float = LOST_RADII) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per frame and hand sensor: in contact in the source, contact lost in the target, worst partner.

    The contact pairs are the Contact Error's (:func:`meshret.metrics.contact.contact_distances`,
    closer than :data:`~meshret.metrics.contact.CONTACT_RADII` arm radii in the source).

    Args:
        src_pts, tgt_pts: (T, S, 3) posed sensors of the source and the target, cm.
        observers, targets: hand and body sensor indices.
        valid: (S,) sensors valid on both characters.
        radius_src, radius_tgt: arm radii, cm.
        lost: a pair is lost where its distance grew by more than this many arm radii.

    Returns:
        ``in_contact`` (T, S) bool (hand sensors with a source contact), ``lost`` (T, S) bool (hand
        sensors with a lost contact pair) and ``partner`` (T, S) int (the body sensor of the pair
        that grew most, -1 where none was lost).
    """
    from ..metrics.contact import contact_distances

    obs = torch.as_tensor(observers, dtype=torch.int64)
    tar = torch.as_tensor(targets, dtype=torch.int64)
    T, S = src_pts.shape[:2]
    in_contact = np.zeros((T, S), dtype=bool)
    lost_mask = np.zeros((T, S), dtype=bool)
    partner = np.full((T, S), -1, dtype=np.int64)
    if obs.numel() == 0 or tar.numel() == 0:
        return in_contact, lost_mask, partner
    a, b, idx = contact_distances(src_pts, tgt_pts, obs, tar, valid, valid, radius_src, radius_tgt, return_index=True)
    frame, hand, body = idx[:, 1].numpy(), obs[idx[:, 2]].numpy(), tar[idx[:, 3]].numpy()
    in_contact[frame, hand] = True
    growth = (b - a).numpy()
    gone = growth > lost
    if gone.any():
        # the pair that grew most per (frame, hand sensor): sort by growth, keep each key's last
        f, h, t, g = frame[gone], hand[gone], body[gone], growth[gone]
        order = np.lexsort((g, h, f))
        f, h, t = f[order], h[order], t[order]
        last = np.ones(len(f), dtype=bool)
        last[:-1] = (f[1:] != f[:-1]) | (h[1:] != h[:-1])
        lost_mask[f[last], h[last]] = True
        partner[f[last], h[last]] = t[last]
    return in_contact, lost_mask, partner


def contact_scores(source_char, source_clip, target_char=None, target_clip=None, *, layout="paper",
                   what: str = "contact", parts: tuple[str, ...] | None = ("torso",)) -> np.ndarray:
    """(T,) per-frame score for picking frames.

    ``what='contact'``: the number of source contact pairs (hand sensor, body sensor closer than the
    arm diameter) with body sensors in ``parts`` (the torso by default: many when the hands rest on
    the torso or the arms are crossed, few for hands hanging against the thighs; ``None``: every
    body sensor). ``what='lost'``: the number of source contact pairs (any body sensor) lost in the
    target (needs the target).
    """
    from ..skeleton import PART_INDEX

    if what == "lost":
        if target_char is None:
            raise ValueError("contact_scores(what='lost') needs the target character and clip")
        (Rs, rs, _), (Rt, rt, _) = align_clips(source_clip, target_clip)
    else:
        Rs, rs, _ = as_clip(source_clip)
    ss = _sensor_set(source_char, layout)
    ps = posed_sensor_points(source_char, ss, Rs, rs)
    obs, tar = sensor_groups(ss, layout)
    if what == "contact" and parts:
        keep = torch.isin(ss.part[tar], torch.tensor([PART_INDEX[p] for p in parts]))
        tar = tar[keep]
    valid = ss.valid
    if what == "lost":
        st = _sensor_set(target_char, layout)
        pt = posed_sensor_points(target_char, st, Rt, rt)
        valid = valid & st.valid
    ok = valid[obs][:, None] & valid[tar][None, :] & (obs[:, None] != tar[None, :])
    out = np.zeros(ps.shape[0])
    for s in range(0, ps.shape[0], 128):
        a = torch.cdist(ps[s:s + 128, obs], ps[s:s + 128, tar]) / float(source_char.arm_radius)
        c = ok & (a < CONTACT_RADII)
        if what == "lost":
            b = torch.cdist(pt[s:s + 128, obs], pt[s:s + 128, tar]) / float(target_char.arm_radius)
            c = c & (b - a > LOST_RADII)
        out[s:s + 128] = c.sum((1, 2)).numpy()
    return out
