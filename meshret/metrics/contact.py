"""Contact Error (paper appendix B): lost hand–body contacts, in units of each character's arm radius.

Sensor pairs ``(k, l)`` between hand sensors ``k`` (observers) and body sensors ``l`` (targets). In
the source motion on character A, the pairs closer than the arm diameter ``d_src = 2 R_A`` at frame
``t`` are the contacts. For each contact the same pair is looked up in the retargeted motion on
character B, and with ``a = ‖d_A‖ / R_A`` and ``b = ‖d̂_B‖ / R_B`` (each distance normalised by its
own character's arm radius)::

    error = (a − b)²   if b > a   (the pair drifted apart: the contact was lost or loosened)
            0          otherwise  (kept, or closer)

Contact Error is the mean over all contact pairs of all frames (0, with a count of 0, when the
source has no contact). Note: the case condition typeset in the appendix (``a > b``) is the reverse
of its own text ("If the distance between these sensor pairs in the retargeted motion exceeded that
in the source action, we calculated the MSE ... otherwise, the contact error was zero") and of the
design notes; we follow the text: only pairs that got *farther* apart count. With the typeset
condition the metric would reward losing contacts and penalise pressing hands onto the body.

A pair counts only where both sensors are valid on both characters (a sensor whose ray missed the
mesh is invalid); a sensor paired with itself is skipped.
"""

from __future__ import annotations

import torch

#: A source contact: a hand-body sensor pair closer than this many arm radii (the arm diameter).
CONTACT_RADII = 2.0


def _valid(v, shape_ts) -> torch.Tensor:
    """Valid masks as (N, T, S) bool, from (S,), (T, S) or (*B, T, S)."""
    N, T, S = shape_ts
    if v is None:
        return torch.ones(1, 1, S, dtype=torch.bool)
    v = torch.as_tensor(v, dtype=torch.bool)
    if v.ndim == 1:
        return v.reshape(1, 1, S)
    if v.ndim == 2:
        return v.reshape(1, T, S)
    return v.reshape(N, T, S)


def contact_distances(src_pos, tgt_pos, observers, targets, valid_src=None, valid_tgt=None,
                      radius_src: float = 1.0, radius_tgt: float = 1.0, frames_per_step: int = 64,
                      return_frames: bool = False, return_index: bool = False):
    """Normalised distances of the source contact pairs in the source and the retargeted motion.

    Args:
        src_pos: (*B, T, S, 3) posed sensor positions of the source motion on character A, cm.
        tgt_pos: (*B, T, S, 3) the same sensors on character B in the retargeted motion, cm.
        observers: hand sensor indices (K,); targets: body sensor indices (L,).
        valid_src, valid_tgt: (S,), (T, S) or (*B, T, S) bool sensor validity on A and on B.
        radius_src, radius_tgt: arm radii R_A, R_B, cm.
        frames_per_step: frames handled at once (bounds the (T, K, L) temporaries).
        return_frames: also return each pair's frame index in its clip, (n_pairs,) int64.
        return_index: also return each pair's ``(clip, frame, k, l)`` (n_pairs, 4) int64, ``k`` and ``l``
            positions in ``observers`` and ``targets`` (instead of the frames).

    Returns:
        ``a``, ``b``: (n_pairs,) normalised distances ``‖d_A‖ / R_A`` and ``‖d̂_B‖ / R_B`` of every
        contact pair (``‖d_A‖ < 2 R_A``) over all clips and frames (and, with ``return_frames``, the
        pairs' frames).
    """
    src_pos = torch.as_tensor(src_pos, dtype=torch.float32)
    tgt_pos = torch.as_tensor(tgt_pos, dtype=torch.float32, device=src_pos.device)
    if src_pos.shape != tgt_pos.shape:
        raise ValueError(f"contact: source and target sensors differ in shape: {tuple(src_pos.shape)} "
                         f"vs {tuple(tgt_pos.shape)}")
    T, S = src_pos.shape[-3], src_pos.shape[-2]
    src = src_pos.reshape(-1, T, S, 3)
    tgt = tgt_pos.reshape(-1, T, S, 3)
    N = src.shape[0]
    dev = src.device
    obs = torch.as_tensor(observers, dtype=torch.int64).reshape(-1).to(dev)
    tar = torch.as_tensor(targets, dtype=torch.int64).reshape(-1).to(dev)
    valid = _valid(valid_src, (N, T, S)).to(dev) & _valid(valid_tgt, (N, T, S)).to(dev)
    valid = valid.expand(N, T, S)
    not_self = obs[:, None] != tar[None, :]  # (K, L)
    a_all, b_all = [src.new_zeros(0)], [src.new_zeros(0)]
    f_all = [torch.zeros(0, dtype=torch.int64, device=dev)]
    for s in range(0, T, frames_per_step):
        sl = slice(s, s + frames_per_step)
        dA = torch.cdist(src[:, sl, obs], src[:, sl, tar]) / radius_src  # (N, t, K, L)
        dB = torch.cdist(tgt[:, sl, obs], tgt[:, sl, tar]) / radius_tgt
        v = valid[:, sl]
        ok = v[..., obs, None] & v[..., None, tar] & not_self
        contact = ok & (dA < CONTACT_RADII)
        a_all.append(dA[contact])
        b_all.append(dB[contact])
        if return_index:
            f_all.append(contact.nonzero() + torch.tensor([0, s, 0, 0], device=dev))
        elif return_frames:
            f_all.append(contact.nonzero()[:, 1] + s)
    if return_index:
        return torch.cat(a_all), torch.cat(b_all), torch.cat([torch.zeros(0, 4, dtype=torch.int64, device=dev)] + f_all[1:])
    if return_frames:
        return torch.cat(a_all), torch.cat(b_all), torch.cat(f_all)
    return torch.cat(a_all), torch.cat(b_all)


def contact_error(src_pos, tgt_pos, observers, targets, valid_src=None, valid_tgt=None,
                  radius_src: float = 1.0, radius_tgt: float = 1.0) -> tuple[torch.Tensor, int]:
    """Contact Error and the number of contact pairs it averages over (see the module docstring).

    Returns:
        ``(error, n_pairs)``: a scalar tensor (0 when there are no contact pairs) and an int.
    """
    a, b = contact_distances(src_pos, tgt_pos, observers, targets, valid_src, valid_tgt, radius_src, radius_tgt)
    n = int(a.numel())
    if n == 0:
        return a.new_zeros(()), 0
    return lost_contact_errors(a, b).mean(), n


def lost_contact_errors(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-pair error ``(a − b)²`` where ``b > a``, else 0."""
    return torch.where(b > a, (a - b) ** 2, torch.zeros_like(a))


def kept_contact_share(src_pos, tgt_pos, observers, targets, valid_src=None, valid_tgt=None,
                       radius_src: float = 1.0, radius_tgt: float = 1.0,
                       tolerance: float = 0.5) -> tuple[torch.Tensor, int]:
    """Share of the source contact pairs kept in the output: ``|b − a| ≤ tolerance`` (in arm radii).

    Returns ``(share, n_pairs)``; the share is 1 when there are no contact pairs (nothing was lost).
    """
    a, b = contact_distances(src_pos, tgt_pos, observers, targets, valid_src, valid_tgt, radius_src, radius_tgt)
    n = int(a.numel())
    if n == 0:
        return a.new_ones(()), 0
    return ((b - a).abs() <= tolerance).float().mean(), n


def kept_contacts_per_frame(src_pos, tgt_pos, observers, targets, valid_src=None, valid_tgt=None,
                            radius_src: float = 1.0, radius_tgt: float = 1.0,
                            tolerance: float = 0.5) -> tuple[torch.Tensor, torch.Tensor]:
    """(T,) kept and (T,) all source contact pairs per frame (summed over clips): the counts behind
    :func:`kept_contact_share` (arguments as there)."""
    a, b, frame = contact_distances(src_pos, tgt_pos, observers, targets, valid_src, valid_tgt, radius_src,
                                    radius_tgt, return_frames=True)
    T = torch.as_tensor(src_pos).shape[-3]
    kept = (b - a).abs() <= tolerance
    return torch.bincount(frame[kept], minlength=T), torch.bincount(frame, minlength=T)
