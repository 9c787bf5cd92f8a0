"""The network's forward pass without Lightning: what inference and the training task share.

:class:`meshret.task.MeshRetTask` is a LightningModule (importing Lightning and torchmetrics costs
about 2 s of a command's start); a retargeter that only runs the trained network needs none of it.
This module holds the forward pass as functions of the recipe's parts (field, network, sensor layout
tensors), used by the task's training step and by :class:`RetargetNetwork`, the inference-only
module :meth:`meshret.retarget.Retargeter.from_checkpoint` builds. Checkpoints' network weights are the
task's ``net.*`` entries, so a :class:`RetargetNetwork` loads any ``meshret fit`` checkpoint.

Shapes: ``q_src`` (B, T, 22, 6) local rotations (6D), ``root_src`` (B, T, 3) cm; ``src`` / ``tgt`` are
:meth:`meshret.bank.CharacterBank.select` dicts (sensors (B, S, ...), heights (B,) cm, ...).
"""

from __future__ import annotations

from torch import nn

from .registry import ENCODERS, FIELDS, SENSOR_LAYOUTS
from .rotations import rotation_6d_to_matrix
from .sensors import pose_sensors
from .skeleton import CANONICAL_PARENTS

#: The checkpoint format :class:`meshret.task.MeshRetTask` writes and :mod:`meshret.retarget` reads.
CHECKPOINT_FORMAT = 1


def build_layout(recipe: dict):
    """The recipe's sensor layout (``layout`` node, default ``paper``)."""
    return SENSOR_LAYOUTS.build(recipe.get("layout", "paper"), path="layout")


def build_field(recipe: dict, layout):
    """The recipe's pair field (``field`` node) on ``layout``."""
    return FIELDS.build(recipe["field"], path="field", layout=layout)


def build_net(recipe: dict, field) -> nn.Module:
    """The recipe's retargeting network (``model`` node), told the field's width and groups."""
    node = dict(recipe["model"])
    node.setdefault("field_dim", field.dim)
    node.setdefault("groups", list(field.groups))
    return ENCODERS.build(node, path="model")


def copy_pose_inputs(field, coords, R_src, root_src, src: dict, tgt: dict, posed_src, selection,
                     fk_src=None, R_base=None) -> dict:
    """What a network that corrects Copy reads (``reads_copy_pose``): Copy's posed target sensors and
    their field on the source's pairs, both characters' joint positions and the hips' rotation.

    ``R_src``: (B, T, 22, 3, 3) the source's local rotations; ``posed_src`` (B, T, S, 4, 3) its posed
    sensors and ``selection`` the pairs selected on them; ``fk_src`` the source's global joint rotations
    and positions if the caller has them (else computed here). ``R_base``: (B, T, 22, 3, 3) the target
    pose the network corrects when it is not Copy (a network after the arm placement,
    :mod:`meshret.nets.after_stage`: Copy through the placement); the "Copy" entries then describe it."""
    from .kinematics import forward_kinematics
    from .nets.retargeter import retarget_root

    root_copy = retarget_root(root_src, src["hip_height"], tgt["hip_height"])
    R_copy = R_src if R_base is None else R_base
    fk_copy = forward_kinematics(R_copy, root_copy, tgt["offsets"][:, None], CANONICAL_PARENTS)
    posed_copy = pose_sensors(tgt["sensors"], tgt["sensor_weights"], R_copy, root_copy, tgt["offsets"],
                              CANONICAL_PARENTS, global_transforms=fk_copy)
    field_copy = field.compute(posed_copy, selection, tgt["sensor_valid"], src["sensor_valid"], coords,
                               height=tgt["height"])
    g_src, j_src = fk_src if fk_src is not None else \
        forward_kinematics(R_src, root_src, src["offsets"][:, None], CANONICAL_PARENTS)
    j_copy = fk_copy[1]
    return {"posed_src": posed_src, "posed_copy": posed_copy, "field_copy": field_copy, "joints_src": j_src,
            "joints_copy": j_copy, "hips_rotation": g_src[:, :, 0], "radius_src": src["arm_radius"],
            "radius_tgt": tgt["arm_radius"]}


def source_inputs(field, net, coords, parts, q_src, root_src, src: dict, tgt: dict, q_base=None) -> tuple[dict, dict]:
    """Everything the network reads besides the characters' rest geometry, frame by frame.

    ``q_base``: (B, T, 22, 6) the target pose a network after the arm placement corrects (its "Copy"
    inputs are read on it, :func:`copy_pose_inputs`), or None: Copy.

    Returns ``(pieces, extra)``: ``pieces`` = ``{"R_src", "posed_src", "selection", "field_src"}`` (the
    source's rotations as matrices, posed sensors, the pairs selected on them and their field) and
    ``extra`` the Copy pose's inputs for a network that reads them (else ``{}``). Every entry is per
    frame (no frame reads another), so a clip's pieces can be computed once and cut into windows.
    """
    from .kinematics import forward_kinematics

    R_src = rotation_6d_to_matrix(q_src)
    fk_src = forward_kinematics(R_src, root_src, src["offsets"][:, None], CANONICAL_PARENTS)
    posed_src = pose_sensors(src["sensors"], src["sensor_weights"], R_src, root_src, src["offsets"], CANONICAL_PARENTS,
                             global_transforms=fk_src)
    selection = field.select(posed_src, src["sensor_valid"], parts)
    field_src = field.compute(posed_src, selection, src["sensor_valid"], tgt["sensor_valid"], coords,
                              height=src["height"])
    if hasattr(field, "clean_source"):
        field_src = field.clean_source(field_src, posed_src, src["arm_radius"])
    R_base = rotation_6d_to_matrix(q_base) if q_base is not None else None
    extra = copy_pose_inputs(field, coords, R_src, root_src, src, tgt, posed_src, selection, fk_src, R_base) \
        if getattr(net, "reads_copy_pose", False) else {}
    return {"R_src": R_src, "posed_src": posed_src, "selection": selection, "field_src": field_src}, extra


def forward_pass(field, net, coords, parts, q_src, root_src, src: dict, tgt: dict, place: bool = True,
                 q_base=None):
    """Q̂_B for a batch: ``(out, posed_src, selection, field_src)`` with ``out = {"q": (B, T, 22, 6),
    "root": (B, T, 3)}`` (see :meth:`meshret.task.MeshRetTask.retarget`).

    ``q_base``: (B, T, 22, 6) the placed pose a network that reads one (``reads_base_pose``,
    :mod:`meshret.nets.after_stage`) corrects; None: Copy (such a network then corrects Copy).

    ``place``: a network with an output placement stage (``reads_geometry``,
    :mod:`meshret.nets.placed`) is given the characters' geometry and runs it; False leaves it out
    (:class:`~meshret.retarget.Retargeter` runs the stage once over the whole clip instead)."""
    q_base = q_base if getattr(net, "reads_base_pose", False) else None
    p, extra = source_inputs(field, net, coords, parts, q_src, root_src, src, tgt, q_base)
    if q_base is not None:
        extra = {**extra, "q_base": q_base}
    if place and getattr(net, "reads_geometry", False):
        extra = {**extra, "src_geometry": src, "tgt_geometry": tgt}
    if getattr(net, "reads_target_offsets", False):  # a network that solves the arms on the target's bones
        extra = {**extra, "offsets_tgt": tgt["offsets"]}
    out = net(q_src, root_src, p["field_src"], src["sensors"], src["sensor_valid"], tgt["sensors"],
              tgt["sensor_valid"], coords, parts, src["height"], tgt["height"], src["hip_height"],
              tgt["hip_height"], **extra)
    return out, p["posed_src"], p["selection"], p["field_src"]


class RetargetNetwork(nn.Module):
    """A recipe's trained network for inference: its layout, field and ``net`` (no discriminator, losses,
    metrics or Lightning). It has what :class:`meshret.retarget.Retargeter` reads of a task: ``recipe``,
    ``layout``, ``field``, ``net``, ``coords``, ``parts`` and :meth:`retarget`.

    Args:
        recipe: the resolved recipe as plain containers (``layout``, ``field``, ``model`` are read).
    """

    def __init__(self, recipe: dict):
        super().__init__()
        self.recipe = recipe
        self.layout = build_layout(recipe)
        self.field = build_field(recipe, self.layout)
        self.net = build_net(recipe, self.field)
        self.register_buffer("coords", self.layout.coords().float(), persistent=False)
        self.register_buffer("parts", self.layout.parts().long(), persistent=False)

    def load_task_weights(self, state_dict: dict) -> None:
        """Load the network's weights from a task's ``state_dict`` (its ``net.*`` entries; the
        discriminator's ``disc.*`` are not used). RuntimeError, as ``load_state_dict``, when they do not
        fit, or when the state holds other entries (not a MeshRetTask's)."""
        other = sorted({k.split(".")[0] for k in state_dict} - {"net", "disc"})
        if other:
            raise RuntimeError(f"unexpected entries {other} beside net.* and disc.*")
        self.net.load_state_dict({k[4:]: v for k, v in state_dict.items() if k.startswith("net.")})

    def retarget(self, q_src, root_src, src: dict, tgt: dict, place: bool = True, q_base=None):
        """As :meth:`meshret.task.MeshRetTask.retarget`."""
        return forward_pass(self.field, self.net, self.coords, self.parts, q_src, root_src, src, tgt, place, q_base)
