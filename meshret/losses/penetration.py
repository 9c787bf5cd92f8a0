"""A differentiable penetration term: arm points pushed out of the target's other body parts.

Signed-distance proxy from the posed body's own surface frames: for an arm point ``x`` and its nearest
body surface point ``p`` with outward normal ``n`` (a posed sensor and its tangent frame, or a posed
vertex and its normal), ``s = n · (x − p)`` is the signed distance to the tangent plane at ``p``;
``s < 0`` with ``x`` within two arm radii of ``p`` means ``x`` is inside. The penalty is
``mean(relu(margin − s)²) / R²`` over arm points (``R`` the arm radius, ``margin`` ≥ 0 keeps a small
gap), so it is zero when the arms are clear of the body, and its gradient on an inside point is
``−2 (margin − s) n / R²`` per unit weight: it pushes the point out along the surface normal.

Why this proxy: it needs nothing beyond what the network already poses (sensors and their frames), it
is batched (one ``cdist`` + ``min`` per frame), and it is smooth where it matters (inside and near the
surface). A winding number (used by the penetration *metric*, :mod:`meshret.metrics.penetration`)
is exact but costs O(points × faces) and has no useful gradient far inside.
"""

from __future__ import annotations

import torch

from ..registry import LOSSES
from ..sensors.samples import proxy_signed_distance  # noqa: F401  (re-exported: meshret.losses.proxy_signed_distance)
from ..skeleton import ARM_PARTS
from .base import Loss


def penetration_penalty(points, surf_points, surf_normals, radius, surf_valid=None, point_valid=None,
                        margin: float = 0.0) -> torch.Tensor:
    """``mean(relu(margin − s)²) / R²``; ``radius`` (B,) broadcast over the leading batch dimension."""
    lead = points.shape[:-2]
    R = radius.reshape(radius.shape[0], *([1] * (len(lead) - 1)))
    s = proxy_signed_distance(points, surf_points, surf_normals, surf_valid, 2 * R.expand(lead))
    pen = torch.relu(margin - s).nan_to_num(0.0, posinf=0.0) ** 2 / R[..., None] ** 2
    if point_valid is not None:
        pen = pen * point_valid.to(pen.dtype)
        return pen.sum() / point_valid.to(pen.dtype).sum().clamp(min=1)
    return pen.mean()


@LOSSES.register("penetration")
class PenetrationLoss(Loss):
    """Arm sensors of the predicted pose inside the target's torso, head or legs (sensor-frame proxy).

    ctx keys: ``posed_pred`` (B, T, S, 4, 3), ``sensor_parts`` (S,), ``tgt`` (a dict with
    ``sensor_valid`` (B, S) and ``arm_radius`` (B,)).

    Args:
        margin: cm kept between an arm sensor and the body surface (0: touching is fine).
    """

    keys = ("posed_pred", "sensor_parts", "tgt")

    def __init__(self, weight: float = 1.0, margin: float = 0.0):
        super().__init__(weight)
        self.margin = float(margin)

    def forward(self, ctx):
        posed = self.get(ctx, "posed_pred")
        parts = self.get(ctx, "sensor_parts").to(posed.device)
        tgt = self.get(ctx, "tgt")
        arm = (parts == ARM_PARTS[0]) | (parts == ARM_PARTS[1])
        body = ~arm
        valid = tgt["sensor_valid"]
        B, T = posed.shape[:2]
        pts = posed[:, :, arm, 0]
        surf = posed[:, :, body, 0]
        nrm = posed[:, :, body, 1]
        sv = valid[:, body][:, None].expand(B, T, -1)
        pv = valid[:, arm][:, None].expand(B, T, -1)
        return penetration_penalty(pts, surf, nrm, tgt["arm_radius"], sv, pv, self.margin)


@LOSSES.register("surface_penetration")
class SurfacePenetrationLoss(Loss):
    """Arm surface samples of the predicted pose inside the target's body (sample-frame proxy).

    The same signed distance as :class:`PenetrationLoss`, on :mod:`meshret.sensors.samples` (points
    spread by area over the arms and the body, posed like sensors) rather than on the sensors, which
    leave room for a hand to sink between them. ``mean(relu(margin − s)² / R²)`` over arm samples, with
    ``s`` the height above the nearest body sample's tangent plane, counted within ``reach`` arm radii
    of the body (4: a hand sunk deep into a belly still counts).

    ctx keys: ``posed_samples_pred`` (B, T', P, 4, 3) (the first ``n_arm`` on the arms),
    ``samples_n_arm`` (int), ``tgt`` (``arm_radius`` (B,)).
    """

    keys = ("posed_samples_pred", "samples_n_arm", "tgt")

    def __init__(self, weight: float = 1.0, margin: float = 0.5, reach: float = 4.0):
        super().__init__(weight)
        self.margin, self.reach = float(margin), float(reach)

    def forward(self, ctx):
        posed = self.get(ctx, "posed_samples_pred")
        n_arm = int(self.get(ctx, "samples_n_arm"))
        R = self.get(ctx, "tgt")["arm_radius"].to(posed.dtype)
        B, T = posed.shape[:2]
        reach = (self.reach * R).reshape(B, 1).expand(B, T)
        s = proxy_signed_distance(posed[:, :, :n_arm, 0], posed[:, :, n_arm:, 0], posed[:, :, n_arm:, 1], reach=reach)
        pen = torch.relu(self.margin - s).nan_to_num(0.0, posinf=0.0) ** 2 / R.reshape(B, 1, 1) ** 2
        return pen.mean()
