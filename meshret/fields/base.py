"""Sparse sensor-pair fields: the pair selection shared by the DMI field and its ablations.

Paper §3.3: interactions are restricted to groups (an observer part and its target parts) and, per
frame, each observer sensor keeps ``L`` target sensors of every target part, ``round(L · ratio)``
nearest and the rest farthest. Selection is done on the SOURCE character with ``torch.cdist`` +
``topk`` first; only the kept pairs are then turned into features (:meth:`PairField.compute`), and
the same selection applied to the target character's posed sensors gives D̂_B.

Conventions (for every group ``g`` with observer part ``o`` and target parts ``p_1..p_n``):

- observers: every sensor of the layout in part ``o``, ``K_g`` of them, in layout order (the same
  for every character; an observer invalid on a character only has invalid pairs);
- ``M_g = n · L`` pair slots per observer, target part by target part; within a part the
  ``n_near`` nearest come first (ascending distance), then the ``L − n_near`` farthest (descending);
  :attr:`GroupSelection.near` marks the slots;
- invalid source sensors are never selected; when a part has fewer valid sensors than slots,
  the extra slots repeat an index and are marked invalid (never the same pair twice as valid).

The geometric feature of a pair is the subclass's (:class:`~meshret.fields.dmi.DMIField`: the
observer-frame vector; :class:`~meshret.fields.distance_matrix.DistanceMatrixField`: the
height-normalised distance); both append the semantic coordinates ``b_i, b_j, l_i, l_j, φ_i, φ_j``
(``b`` as a float index).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass

import torch

from ..errors import ConfigError, InvalidValueError
from ..registry import near_misses
from ..skeleton import BODY_PARTS, PART_INDEX

#: The paper's interaction groups (appendix C): observer part -> target parts.
PAPER_GROUPS: dict[str, tuple[str, ...]] = {
    "left_arm": ("right_arm", "head", "torso"),
    "right_arm": ("left_arm", "head", "torso"),
    "left_leg": ("right_leg", "torso"),
    "right_leg": ("left_leg", "torso"),
}

SEMANTIC_COLUMNS = ("b_i", "b_j", "l_i", "l_j", "phi_i", "phi_j")


def _extreme_indices(x: torch.Tensor, k: int, largest: bool) -> torch.Tensor:
    """(..., N) -> (..., k) indices of the ``k`` smallest (or largest) entries along the last axis, in
    order (as ``topk(sorted=True)``). For the few slots a field keeps per part (the shipped recipes: 3
    near, 1 far) ``k`` arg-min passes are faster on CPU than ``topk`` over the (B, T, K, N) distances
    (1.3-1.7x measured on a 2-vCPU EPYC; topk was the largest single operation of the bundled
    network's inference)."""
    if k > 4:
        return x.topk(k, dim=-1, largest=largest, sorted=True).indices
    pick = torch.argmax if largest else torch.argmin
    if k == 1:
        return pick(x, -1, keepdim=True)
    x = x.clone()
    fill = float("-inf") if largest else float("inf")
    out = []
    for _ in range(k):
        i = pick(x, -1, keepdim=True)
        out.append(i)
        x.scatter_(-1, i, fill)
    return torch.cat(out, -1)


@dataclass
class GroupSelection:
    """Pairs of one interaction group.

    Attributes:
        observer_part: the observer part's name.
        target_parts: the target parts' names, in slot order.
        observers: (K,) long sensor indices of the observers.
        targets: (B, T, K, M) long sensor indices of the targets.
        valid: (B, T, K, M) bool, the slot holds a selected pair of valid source sensors.
        near: (M,) bool, the slot is a nearest-pair slot (else farthest).
    """

    observer_part: str
    target_parts: tuple[str, ...]
    observers: torch.Tensor
    targets: torch.Tensor
    valid: torch.Tensor
    near: torch.Tensor


@dataclass
class PairSelection:
    """The selected pairs of every group (an ordered dict ``name -> GroupSelection``)."""

    groups: "OrderedDict[str, GroupSelection]"
    L: int
    n_near: int


@dataclass
class GroupField:
    """The field of one interaction group.

    Attributes:
        values: (B, T, K, M, P) pair features: geometric part then the 6 semantic coordinates
            (zeros where ``validity`` is False).
        vectors: (B, T, K, M, G) the geometric part (``values[..., :G]``): d in cm for ``dmi`` (G = 3),
            the height-normalised distance for ``distance_matrix`` (G = 1).
        validity: (B, T, K, M) bool: selected ∧ both sensors valid on this character (∧ on the other).
        observers: (K,) and targets (B, T, K, M) sensor indices; near (M,) nearest-pair slots.
    """

    values: torch.Tensor
    vectors: torch.Tensor
    validity: torch.Tensor
    observers: torch.Tensor
    targets: torch.Tensor
    near: torch.Tensor


class FieldValue(Mapping):
    """A field: an ordered mapping ``group name -> GroupField`` (also as ``.groups``).

    ``columns`` names the P feature columns; ``coords`` (S, 3) are the semantic coordinates the pairs'
    sensor indices refer to (None when unknown; the DMI encoder precomputes per-pair tables from them).
    """

    def __init__(self, groups: "OrderedDict[str, GroupField]", columns: tuple[str, ...],
                 coords: torch.Tensor | None = None):
        self.groups = groups
        self.columns = tuple(columns)
        self.coords = coords

    def __getitem__(self, name: str) -> GroupField:
        return self.groups[name]

    def __iter__(self):
        return iter(self.groups)

    def __len__(self) -> int:
        return len(self.groups)

    def __repr__(self) -> str:
        shapes = ", ".join(f"{k}: {tuple(v.values.shape)}" for k, v in self.groups.items())
        return f"FieldValue({shapes}; columns={self.columns})"


def field_part(group, name: str) -> torch.Tensor:
    """``group.name`` for a field group object (:class:`GroupField`), or ``group[name]`` for a mapping."""
    if isinstance(group, Mapping):
        return group[name]
    return getattr(group, name)


def _parse_groups(groups) -> "OrderedDict[str, tuple[str, ...]]":
    if groups is None:
        groups = PAPER_GROUPS
    if isinstance(groups, Mapping):
        items = list(groups.items())
    else:
        try:
            items = [(o, t) for o, t in groups]
        except (TypeError, ValueError):
            raise ConfigError(f"field.groups: expected {{observer: [targets]}} or [[observer, [targets]], ...], "
                              f"got {groups!r}") from None
    out: OrderedDict[str, tuple[str, ...]] = OrderedDict()
    for obs, targets in items:
        targets = (targets,) if isinstance(targets, str) else tuple(targets)
        for p in (obs, *targets):
            if p not in PART_INDEX:
                raise ConfigError(f"field.groups: unknown body part {p!r}{near_misses(p, BODY_PARTS)} "
                                  f"(parts: {', '.join(BODY_PARTS)})")
        if not targets:
            raise ConfigError(f"field.groups.{obs}: no target parts")
        out[str(obs)] = targets
    return out


def _gather_sensors(x: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """x (B, T, S, *F), idx (B, T, K, M) -> (B, T, K, M, *F)."""
    B, T, K, M = idx.shape
    feat = x.shape[3:]
    flat = idx.reshape(B, T, K * M, *([1] * len(feat))).expand(B, T, K * M, *feat)
    return torch.gather(x, 2, flat).reshape(B, T, K, M, *feat)


def _gather_valid(valid: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """valid (B, S), idx (B, T, K, M) -> (B, T, K, M) bool."""
    B, T, K, M = idx.shape
    return torch.gather(valid[:, None, :].expand(B, T, -1), 2, idx.reshape(B, T, K * M)).reshape(B, T, K, M)


class PairField:
    """Base class of the sparse pair fields. Subclasses implement :meth:`geometry`.

    Args:
        L: target sensors per target part (paper: 20).
        proximal_ratio: fraction of them that are the nearest (1.0: ``cls`` ablation, 0.0: ``far``).
        groups: ``{observer part: [target parts]}`` (default :data:`PAPER_GROUPS`).
        layout: the sensor layout (object, name or node) that gives the default sensor parts and
            semantic coordinates; default ``paper``.
    """

    columns_geometry: tuple[str, ...] = ()

    def __init__(self, L: int = 20, proximal_ratio: float = 0.5, groups=None, layout="paper"):
        if int(L) != L or L < 1:
            raise ConfigError(f"field.L: expected a positive integer, got {L!r}")
        if not 0.0 <= float(proximal_ratio) <= 1.0:
            raise ConfigError(f"field.proximal_ratio: expected a number in [0, 1], got {proximal_ratio!r}")
        self.L = int(L)
        self.proximal_ratio = float(proximal_ratio)
        self.n_near = int(round(self.L * self.proximal_ratio))
        self.n_far = self.L - self.n_near
        self.groups = _parse_groups(groups)
        from ..sensors.layouts import as_layout

        self.layout = as_layout(layout) if layout is not None else None
        self._parts = self.layout.parts() if self.layout is not None else None
        self._coords = self.layout.coords() if self.layout is not None else None

    @property
    def columns(self) -> tuple[str, ...]:
        return self.columns_geometry + SEMANTIC_COLUMNS

    @property
    def dim(self) -> int:
        """P, the number of feature columns."""
        return len(self.columns)

    def group_sizes(self, parts: torch.Tensor | None = None) -> "OrderedDict[str, tuple[int, int]]":
        """``name -> (K_g, M_g)``."""
        parts = self._resolve(parts, None)[0]
        return OrderedDict((g, (int((parts == PART_INDEX[g]).sum()), len(t) * self.L)) for g, t in self.groups.items())

    def _resolve(self, parts, coords):
        if parts is None:
            if self._parts is None:
                raise InvalidValueError("field: no sensor parts given and the field was built without a layout")
            parts = self._parts
        if coords is None:
            coords = self._coords
        return torch.as_tensor(parts).long(), coords

    # ------------------------------------------------------------------------------------------------
    @torch.no_grad()
    def select(self, posed: torch.Tensor, valid: torch.Tensor, parts: torch.Tensor | None = None) -> PairSelection:
        """Select the pairs on the source.

        Args:
            posed: (B, T, S, 4, 3) posed sensors (:func:`meshret.sensors.pose_sensors`).
            valid: (B, S) or (S,) bool sensor validity of the source character(s).
            parts: (S,) long part of each sensor (default: the field's layout).

        Returns:
            A :class:`PairSelection` (indices; no gradient).
        """
        posed, valid = _check(posed, valid)
        parts, _ = self._resolve(parts, None)
        parts = parts.to(posed.device)
        if parts.shape[0] != posed.shape[2]:
            raise InvalidValueError(
                f"field.select: {parts.shape[0]} sensor parts for {posed.shape[2]} sensors; pass parts= (the "
                f"SensorSet's .part) or build the field on the sensors' layout (FIELDS.build(node, layout=...))")
        B, T = posed.shape[:2]
        pts = posed[:, :, :, 0]
        dev = posed.device
        out: OrderedDict[str, GroupSelection] = OrderedDict()
        for name, targets in self.groups.items():
            obs = torch.nonzero(parts == PART_INDEX[name]).squeeze(1)
            K, M = obs.numel(), len(targets) * self.L
            p_obs = torch.index_select(pts, 2, obs).reshape(B * T, K, 3)
            tgt = torch.zeros(B, T, K, M, dtype=torch.long, device=dev)
            slot_ok = torch.zeros(B, M, dtype=torch.bool, device=dev)
            for n, part in enumerate(targets):
                cols = torch.nonzero(parts == PART_INDEX[part]).squeeze(1)
                self._select_part(p_obs, torch.index_select(pts, 2, cols), valid[:, cols], cols,
                                  tgt[..., n * self.L:(n + 1) * self.L], slot_ok[:, n * self.L:(n + 1) * self.L])
            ok = (slot_ok[:, None, None, :] & valid[:, obs][:, None, :, None]).expand(B, T, K, M)
            near = (torch.arange(M, device=dev) % self.L) < self.n_near
            out[name] = GroupSelection(name, tuple(targets), obs, tgt, ok, near)
        return PairSelection(out, self.L, self.n_near)

    def _select_part(self, p_obs, p_tgt, valid_tgt, cols, tgt_out, ok_out):
        """Top-k nearest and farthest valid targets of one part, written into ``tgt_out`` (B, T, K, L)
        (sensor indices) and ``ok_out`` (B, L) (slot validity: a slot is valid when its rank is below
        the part's number of valid sensors, the far slots after the near ones)."""
        B, T, K, L = tgt_out.shape
        N = p_tgt.shape[2]
        if N == 0 or K == 0:
            return
        # direct differences, not the |x|² + |y|² − 2x·y matrix product: ~8x faster here on CPU, and exact
        dist = torch.cdist(p_obs, p_tgt.reshape(B * T, N, 3),
                           compute_mode="donot_use_mm_for_euclid_dist").reshape(B, T, K, N)
        penalty = (~valid_tgt).to(dist.dtype)[:, None, None, :] * 1e12  # invalid targets sort last
        n_valid = valid_tgt.sum(-1, keepdim=True)  # (B, 1)
        rank = torch.arange(L, device=dist.device)
        for lo, n, sign in ((0, self.n_near, 1.0), (self.n_near, self.n_far, -1.0)):
            if n == 0:
                continue
            k = min(n, N)
            i = _extreme_indices(dist + penalty if sign > 0 else dist - penalty, k, largest=sign < 0)
            glob = torch.index_select(cols, 0, i.reshape(-1)).reshape(i.shape)
            tgt_out[..., lo:lo + k] = glob
            if k < n:  # fewer sensors than slots: repeat the last, marked invalid below
                tgt_out[..., lo + k:lo + n] = glob[..., -1:]
        # near slot r valid iff r < n_valid; far slot r iff r < n_valid − n_near (never a pair twice)
        ok_out[:] = torch.where(rank < self.n_near, rank[None] < n_valid, (rank - self.n_near)[None] < n_valid - self.n_near)

    # ------------------------------------------------------------------------------------------------
    def geometry(self, p_i, frames_i, p_j, height):  # pragma: no cover - interface
        """(B, T, K, 3), (B, T, K, 3, 3), (B, T, K, M, 3), (B,) or None -> (B, T, K, M, G)."""
        raise NotImplementedError

    def compute(self, posed: torch.Tensor, selection: PairSelection, valid_self: torch.Tensor,
                valid_other: torch.Tensor | None = None, coords: torch.Tensor | None = None,
                height: torch.Tensor | None = None) -> FieldValue:
        """Features of the selected pairs on one character's posed sensors (differentiable in ``posed``).

        Args:
            posed: (B, T, S, 4, 3) posed sensors of this character.
            selection: pairs chosen on the source (:meth:`select`).
            valid_self: (B, S) or (S,) validity of this character's sensors.
            valid_other: validity of the other character's sensors: pairs invalid there are invalid here
                too, so D_A and D̂_B share one mask (M_tgt = M_src minus B's invalid sensors).
            coords: (S, 3) semantic coordinates (default: the field's layout).
            height: (B,) heights in cm (needed by ``distance_matrix``).
        """
        posed, valid_self = _check(posed, valid_self)
        _, coords = self._resolve(torch.zeros(0), coords)
        if coords is None:
            raise InvalidValueError("field.compute: no semantic coordinates given and the field has no layout")
        coords = coords.to(posed.device, posed.dtype)
        if valid_other is not None:
            valid_other = _check(posed, valid_other)[1]
        out: OrderedDict[str, GroupField] = OrderedDict()
        for name, sel in selection.groups.items():
            obs, tgt = sel.observers.to(posed.device), sel.targets.to(posed.device)
            obs_s = torch.index_select(posed, 2, obs)
            p_i, f_i = obs_s[:, :, :, 0], obs_s[:, :, :, 1:]
            p_j = _gather_sensors(posed[:, :, :, 0], tgt)
            geo = self.geometry(p_i, f_i, p_j, height)
            ok = sel.valid.to(posed.device) & valid_self[:, obs][:, None, :, None] & _gather_valid(valid_self, tgt)
            if valid_other is not None:
                ok = ok & valid_other[:, obs][:, None, :, None] & _gather_valid(valid_other, tgt)
            sem = _semantics(coords, obs, tgt)
            values = torch.cat([geo, sem], dim=-1).masked_fill_(~ok[..., None], 0.0)
            out[name] = GroupField(values, values[..., :geo.shape[-1]], ok, obs, tgt, sel.near)
        return FieldValue(out, self.columns, coords)

    def __call__(self, posed: torch.Tensor, valid: torch.Tensor, coords: torch.Tensor | None = None,
                 parts: torch.Tensor | None = None, height: torch.Tensor | None = None) -> FieldValue:
        """Select on ``posed`` and compute there (the source's own field D_A)."""
        return self.compute(posed, self.select(posed, valid, parts), valid, coords=coords, height=height)

    def __repr__(self) -> str:
        return (f"{type(self).__name__}(L={self.L}, proximal_ratio={self.proximal_ratio}, "
                f"groups={dict(self.groups)})")


def _semantics(coords: torch.Tensor, obs: torch.Tensor, tgt: torch.Tensor) -> torch.Tensor:
    """(B, T, K, M, 6) ``[b_i, b_j, l_i, l_j, φ_i, φ_j]`` of the pairs (observer k, sensor tgt[..., k, m]).

    One ``index_select`` from a small (K·S, 6) table of every observer/sensor combination: much faster
    than gathering and interleaving the columns pair by pair.
    """
    S, K = coords.shape[0], obs.numel()
    c_i = coords[obs][:, None, :].expand(K, S, 3)
    c_j = coords[None, :, :].expand(K, S, 3)
    table = torch.stack([c_i, c_j], dim=-1).reshape(K * S, 6)  # [b_i, b_j, l_i, l_j, φ_i, φ_j]
    flat = (torch.arange(K, device=tgt.device)[:, None] * S + tgt).reshape(-1)
    return torch.index_select(table, 0, flat).reshape(*tgt.shape, 6)


def _check(posed: torch.Tensor, valid: torch.Tensor):
    if posed.ndim != 5 or posed.shape[-2:] != (4, 3):
        raise InvalidValueError(f"field: posed sensors must be (B, T, S, 4, 3), got {tuple(posed.shape)}")
    valid = torch.as_tensor(valid, device=posed.device).bool()
    if valid.ndim == 1:
        valid = valid.expand(posed.shape[0], -1)
    if valid.shape != (posed.shape[0], posed.shape[2]):
        raise InvalidValueError(f"field: validity must be (B, S) = ({posed.shape[0]}, {posed.shape[2]}), "
                                f"got {tuple(valid.shape)}")
    return posed, valid
