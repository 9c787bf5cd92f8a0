"""The layout of a procedural body: joints, weighting segments and SDF primitives (cm) of a :class:`BodyShape`.

How the primitives are unioned, meshed and skinned is :mod:`meshret.procedural.bodies`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, Skeleton
from .sdf import Ellipsoid, Loft, RoundBox, RoundCone
from .shapes import BodyShape

__all__ = ["BodyLayout", "body_layout", "make_skeleton"]

#: Blend radius of each limb into the core, and of head into torso (fractions of the unit height).
_K_TORSO, _K_HEAD, _K_NECK, _K_ARM, _K_LEG, _K_LEG_CROTCH = 0.04, 0.02, 0.03, 0.012, 0.03, 0.008
#: Minimum clear gap between the thighs just below the crotch (unit height).
_LEG_GAP = 0.022


@dataclass
class BodyLayout:
    """What :func:`~meshret.procedural.bodies.make_character` builds from: joints, weighting segments, primitives (cm).

    Attributes:
        joints: (22, 3) rest joint positions.
        ends: implied end points of the leaf bones: ``"Head"``, ``"LeftHand"``, ``"LeftToeBase"``, ...
        segments: (joint index, a, b) weighting segments; each is driven by its joint.
        groups: primitive group (``torso``, ``head``, ``left_arm``, ...) -> list of (primitive, blend
            radius with the union of the previous ones); the skinning regions are
            :data:`meshret.procedural.bodies.REGIONS`.
        limb_k: blend radius of each limb region into the core; ``core_k`` the head-torso blend.
        leg_k: (heights, radii) of the legs' blend into the core, which narrows below the crotch so
            that the two crotch fillets cannot bridge the thighs.
        scale: cm per unit of the average body (``height_cm / unit height``).
    """

    joints: np.ndarray
    ends: dict
    segments: list
    groups: dict
    limb_k: dict
    core_k: float
    leg_k: tuple
    scale: float


def _jitter_factors(seed) -> dict[str, float]:
    names = ("head_w", "head_d", "hand_w", "foot_w", "calf", "biceps", "girth", "chest_y", "belly_y", "jaw")
    if seed is None:
        return {n: 1.0 for n in names}
    rng = np.random.default_rng([int(seed), 7719])
    return {n: float(rng.uniform(0.95, 1.05)) for n in names}


def body_layout(shape: BodyShape, seed=None) -> BodyLayout:
    """Joints, weighting segments and SDF primitives of a shape, in cm.

    ``seed`` (an int) adds small secondary variations (±5 % on head width/depth, hand and foot width,
    calves, biceps, torso girth, chest and belly placement) that leave the skeleton unchanged;
    ``None`` gives none.
    """
    jf = _jitter_factors(seed)
    hs, lr, ar = shape.head_scale, shape.leg_ratio, shape.arm_ratio
    sw, hw, lt = shape.shoulder_width, shape.hip_width, shape.limb_thickness
    bel, ch, nl = shape.belly, shape.chest, shape.neck_length
    g0 = 1.0 + 0.5 * (lt - 1.0)  # torso girth (the skeleton depends on this one only)
    g = g0 * jf["girth"]
    gx = g ** 0.4  # torso widens less than it deepens

    # ---- vertical layout in units of the average height (Mixamo "Man" proportions) ----
    ankle_y = 0.056
    leg = 0.477 * lr
    upleg_y = ankle_y + leg
    knee_y = ankle_y + 0.497 * leg
    hips_y = upleg_y + 0.031
    spine_y = hips_y + 0.055
    spine1_y = spine_y + 0.064
    spine2_y = spine1_y + 0.073
    neck_y = spine2_y + 0.082
    head_y = neck_y + 0.038 * nl
    top_y = head_y + 0.124 * hs
    s = shape.height_cm / top_y

    hx = 0.046 * hw
    knee_x, ankle_x, toe_x = hx + 0.021, hx + 0.038, hx + 0.044
    sh_x, sh_y = 0.035 * sw, neck_y - 0.009
    arm_x, arm_y = 0.106 * sw + 0.012 * (g0 ** 0.4 - 1.0), neck_y - 0.029
    upper, fore, hand = 0.143 * ar, 0.133 * ar, 0.118 * np.sqrt(ar)
    ankle_z, toeb_z, toe_z, heel_z = -0.018, 0.058, 0.098, -0.053

    J = np.zeros((len(CANONICAL_JOINTS), 3))

    def put(name, x, y, z=0.0):
        J[JOINT_INDEX[name]] = (x, y, z)

    put("Hips", 0, hips_y)
    put("Spine", 0, spine_y)
    put("Spine1", 0, spine1_y)
    put("Spine2", 0, spine2_y)
    put("Neck", 0, neck_y)
    put("Head", 0, head_y)
    for side, sg in (("Left", 1.0), ("Right", -1.0)):
        put(f"{side}UpLeg", sg * hx, upleg_y)
        put(f"{side}Leg", sg * knee_x, knee_y, 0.003)
        put(f"{side}Foot", sg * ankle_x, ankle_y, ankle_z)
        put(f"{side}ToeBase", sg * toe_x, 0.012, toeb_z)
        put(f"{side}Shoulder", sg * sh_x, sh_y)
        put(f"{side}Arm", sg * arm_x, arm_y)
        put(f"{side}ForeArm", sg * (arm_x + upper), arm_y)
        put(f"{side}Hand", sg * (arm_x + upper + fore), arm_y)
    Jc = J * s
    P = lambda *v: np.asarray(v, dtype=np.float64) * s  # noqa: E731  unit -> cm
    jp = lambda name: Jc[JOINT_INDEX[name]]  # noqa: E731

    ends = {"Head": P(0, top_y - 0.02 * hs, 0.005 * hs)}
    segs: list[tuple[int, np.ndarray, np.ndarray]] = []

    def seg(name, a, b):
        segs.append((JOINT_INDEX[name], np.asarray(a, float), np.asarray(b, float)))

    seg("Hips", jp("Hips"), jp("Spine"))
    seg("Hips", jp("Hips"), jp("LeftUpLeg"))
    seg("Hips", jp("Hips"), jp("RightUpLeg"))
    seg("Spine", jp("Spine"), jp("Spine1"))
    seg("Spine1", jp("Spine1"), jp("Spine2"))
    seg("Spine2", jp("Spine2"), jp("Neck"))
    seg("Spine2", jp("Spine2"), jp("LeftShoulder"))
    seg("Spine2", jp("Spine2"), jp("RightShoulder"))
    seg("Neck", jp("Neck"), jp("Head"))
    seg("Head", jp("Head"), ends["Head"])
    for side, sg in (("Left", 1.0), ("Right", -1.0)):
        ends[f"{side}Hand"] = jp(f"{side}Hand") + P(sg * hand, 0, 0)
        ends[f"{side}ToeBase"] = P(sg * toe_x, 0.012, toe_z)
        seg(f"{side}Shoulder", jp(f"{side}Shoulder"), jp(f"{side}Arm"))
        seg(f"{side}Arm", jp(f"{side}Arm"), jp(f"{side}ForeArm"))
        seg(f"{side}ForeArm", jp(f"{side}ForeArm"), jp(f"{side}Hand"))
        seg(f"{side}Hand", jp(f"{side}Hand"), ends[f"{side}Hand"])
        seg(f"{side}UpLeg", jp(f"{side}UpLeg"), jp(f"{side}Leg"))
        seg(f"{side}Leg", jp(f"{side}Leg"), jp(f"{side}Foot"))
        seg(f"{side}Foot", jp(f"{side}Foot"), jp(f"{side}ToeBase"))
        seg(f"{side}Foot", jp(f"{side}Foot"), P(sg * ankle_x, 0.02, heel_z + 0.012))  # heel
        seg(f"{side}ToeBase", jp(f"{side}ToeBase"), ends[f"{side}ToeBase"])

    # ---- primitives ----
    groups: dict[str, list] = {}
    girdle_x, girdle_r = 0.07 * sw, 0.031 * g ** 0.5
    # the upper arm starts just lateral to the shoulder joint but always overlaps the girdle by 0.01
    r_up = min(0.031 * lt, 0.034 * g ** 0.5)  # and does not rise above the shoulder line
    arm_start = min(arm_x + 0.008, girdle_x + girdle_r + r_up - 0.01)
    # torso: a loft of elliptical sections (front and back depths apart, so the belly and chest push the
    # front out), closed below by the pelvis and above by the shoulder girdle
    bump = np.array([0.01, 0.03, 0.065, 0.045, 0.01, 0.0]) * bel * jf["belly_y"]
    torso = Loft(
        ys=P(hips_y - 0.045, hips_y - 0.01, spine_y + 0.015, spine1_y + 0.02, spine2_y + 0.015, arm_y + 0.005),
        a=P(*(np.array([0.086 * hw, 0.09 * hw, 0.079 * (0.4 * sw + 0.6 * hw), 0.086 * sw, 0.094 * sw, 0.086 * sw])
              * gx + np.array([0.0, 0.005, 0.02, 0.012, 0.0, 0.0]) * bel)),
        bf=P(*(np.array([0.055, 0.058, 0.054, 0.058 * (1 + 0.5 * (ch - 1)), 0.062 * ch, 0.036]) * g + bump * g)),
        bb=P(*(np.array([0.068, 0.066, 0.05, 0.052, 0.056, 0.04]) * g)),
        cz=P(-0.005, -0.004, 0.0, 0.0, 0.002 * jf["chest_y"], -0.006),
    )
    groups["torso"] = [
        (torso, 0.0),
        (Ellipsoid(P(0, hips_y - 0.03, -0.004), P(0.087 * hw * gx, 0.058, 0.064 * g)), _K_TORSO),  # pelvis
        (RoundCone(P(-girdle_x, arm_y + 0.002, -0.004), P(girdle_x, arm_y + 0.002, -0.004),
                   girdle_r * s, girdle_r * s), _K_TORSO),  # shoulder girdle
    ]
    hs_w, hs_d = hs * jf["head_w"], hs * jf["head_d"]
    groups["head"] = [
        (RoundCone(P(0, neck_y - 0.04, -0.008), P(0, head_y + 0.02 * hs, -0.004), 0.034 * s * g ** 0.5,
                   0.03 * s * g ** 0.3), 0.0),
        (Ellipsoid(P(0, head_y + 0.06 * hs, 0.008 * hs), P(0.048 * hs_w, 0.064 * hs, 0.057 * hs_d)), _K_HEAD),
        (Ellipsoid(P(0, head_y + 0.016 * hs, 0.024 * hs), P(0.034 * hs_w, 0.03 * hs, 0.036 * hs_d * jf["jaw"])),
         _K_HEAD),  # jaw / chin
    ]

    # thigh radius at the crotch limited so that the legs stay apart
    crotch_y = hips_y - 0.03 - 0.058
    thigh_x = hx + 0.01  # the top of the thigh sits a little lateral to the hip joint
    t_c = np.clip((upleg_y - crotch_y) / (upleg_y - knee_y), 0.0, 1.0)
    x_c = thigh_x + t_c * (knee_x - thigh_x)
    r_knee = min(0.03 * lt ** 0.8, knee_x - _LEG_GAP / 2)
    r_max = x_c - _LEG_GAP / 2  # largest thigh radius at the crotch that keeps the gap
    r_th1 = max(min(0.045 * lt, 0.06, (r_max - t_c * r_knee) / (1.0 - t_c)), 0.6 * r_knee)
    hand_w = jf["hand_w"] * np.sqrt(ar) * max(1.0, lt) ** 0.25
    hand_t = max(1.0, lt) ** 0.35
    for side, sg in (("left", 1.0), ("right", -1.0)):
        Side = side.capitalize()
        wrist = jp(f"{Side}Hand")
        elbow = jp(f"{Side}ForeArm")
        hv = lambda x, y, z: wrist + P(sg * x, y, z)  # noqa: E731  hand-local offsets
        groups[f"{side}_arm"] = [
            (RoundCone(P(sg * arm_start, arm_y, 0), elbow, r_up * s * jf["biceps"], 0.022 * s * lt), 0.0),
            (RoundCone(elbow, wrist, 0.022 * s * lt ** 0.75, 0.0138 * s * lt ** 0.5), 0.008),
            (RoundBox(hv(0.036 * np.sqrt(ar), 0.0, 0.0), P(0.027 * np.sqrt(ar), 0.0095 * hand_t, 0.026 * hand_w),
                      0.008 * s), 0.008),
            (Ellipsoid(hv(0.085 * np.sqrt(ar), -0.001, 0.0), P(0.033 * np.sqrt(ar), 0.0085 * hand_t, 0.024 * hand_w)),
             0.006),
            (RoundCone(hv(0.012, -0.004, 0.017 * hand_w), hv(0.036, -0.008, 0.047 * hand_w), 0.0085 * s * hand_t,
                       0.0075 * s * hand_t), 0.005),  # thumb
        ]
        knee = jp(f"{Side}Leg")
        upleg = jp(f"{Side}UpLeg")
        ankle = jp(f"{Side}Foot")
        fw = 0.024 * jf["foot_w"] * max(1.0, lt) ** 0.3
        groups[f"{side}_leg"] = [
            (RoundCone(upleg + P(sg * (thigh_x - hx), 0.0, 0), knee, r_th1 * s, r_knee * s), 0.0),
            (RoundCone(knee, ankle, r_knee * s, 0.018 * s * lt ** 0.5), 0.015),
            (Ellipsoid(knee + (ankle - knee) * 0.3 + P(0, 0, -0.01),
                       P(0.024 * lt * jf["calf"], 0.07 * lr, 0.026 * lt * jf["calf"])), 0.02),  # calf
            (RoundBox(P(sg * ankle_x, 0.024, (heel_z + toeb_z + 0.007) / 2),
                      P(fw, 0.024, (toeb_z + 0.007 - heel_z) / 2), 0.014 * s), 0.012),  # heel..ball
            (RoundBox(P(sg * toe_x, 0.013, (toeb_z - 0.01 + toe_z) / 2), P(fw, 0.013, (toe_z - toeb_z + 0.01) / 2),
                      0.011 * s), 0.01),  # toes
        ]
    # blend radii from units to cm (the first entry of each group has none)
    groups = {name: [(prim, k * s) for prim, k in lst] for name, lst in groups.items()}
    limb_k = {"left_arm": _K_ARM * s, "right_arm": _K_ARM * s, "left_leg": _K_LEG * s, "right_leg": _K_LEG * s}
    leg_k = (P(crotch_y - 0.015, crotch_y + 0.03), P(_K_LEG_CROTCH, _K_LEG))
    return BodyLayout(Jc, ends, segs, groups, limb_k, _K_NECK * s, leg_k, s)


def make_skeleton(shape: BodyShape | None = None) -> Skeleton:
    """The canonical 22-joint T-pose skeleton of a shape (cm, Y up, facing +Z, left at +X, feet on y = 0)."""
    lay = body_layout(shape or BodyShape())
    return Skeleton.from_rest_positions(CANONICAL_JOINTS, CANONICAL_PARENTS, lay.joints.astype(np.float32))
