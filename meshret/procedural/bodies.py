"""Procedural skinned characters: interpretable body shapes, canonical skeletons, smooth watertight meshes.

A :class:`BodyShape` (height, head size, leg/arm ratios, widths, limb thickness, belly, chest, neck)
gives a canonical 22-joint T-pose skeleton (:func:`make_skeleton`, Mixamo-like proportions, cm, Y up,
facing +Z, the character's left at +X, feet on y = 0) and a skinned character
(:func:`make_character`):

* the body is one signed-distance field, a smooth union (polynomial smooth minimum) of primitives
  around the bones: the torso a loft of elliptical sections whose front depth carries the belly and
  chest, closed by a pelvis ellipsoid and a shoulder-girdle capsule; the neck a round cone, the head
  and jaw ellipsoids; limbs tapered round cones (plus a calf); hands a flattened rounded-box palm,
  a flattened ellipsoid for the fingers and a thumb; feet rounded boxes pointing +Z. It is evaluated
  on a regular grid only near each primitive (see :mod:`meshret.procedural.sdf`), meshed with marching
  cubes and cleaned with trimesh (largest component, outward normals, light Taubin smoothing): one
  watertight surface;
* the union is structured so that limbs never blend with each other: ``body = min over limbs of
  smin(core, limb, k_limb)`` with ``core = smin(torso, head)``, a small ``k`` at the shoulders (the
  arm is not fused with the torso along its length) and left and right legs that meet only through
  the pelvis (they are separate below the crotch);
* skin weights come from distances to the bone segments, ``w ∝ d^-p`` over the bones of the vertex's
  own body region (torso, neck, skull, each arm, each hand, each leg; :data:`REGIONS`), the region
  being the primitives that dominate the field there, softened across the seams so that the weights
  are continuous (so an arm's bones never reach the torso beyond the shoulder seam); at most 4
  influences per vertex; a bone
  from joint ``j`` to its child is driven by ``j`` (upper arm -> LeftArm, forearm -> LeftForeArm,
  hand -> LeftHand, thigh -> LeftUpLeg, shin -> LeftLeg, foot -> LeftFoot, toes -> LeftToeBase,
  neck -> Neck, head -> Head, shoulder top and the root of the upper arm -> LeftShoulder, chest ->
  Spine2, belly -> Spine/Spine1, pelvis -> Hips). Rows sum to 1; the part labels are derived from
  the weights by :func:`meshret.character.default_parts` as for every other character.

:func:`make_population` builds a varied set (the presets, then random shapes) for datasets.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..character import Character
from ..errors import InvalidValueError
from ..skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX, Skeleton
from .sdf import Ellipsoid, GridField, Loft, RoundBox, RoundCone, group_sdf, smin_banded

__all__ = ["BodyShape", "PRESETS", "make_skeleton", "make_character", "make_population", "body_layout"]


# --------------------------------------------------------------------------------------------------
# Shape parameters
# --------------------------------------------------------------------------------------------------


@dataclass
class BodyShape:
    """Interpretable body proportions; the defaults are an average adult.

    Every parameter but ``height_cm`` and ``belly`` is a multiplier of the average proportion (1.0).

    Attributes:
        height_cm: standing height (feet to top of head), cm; 90..260.
        head_scale: head size (1.6+ is a cartoon head); 0.7..2.0.
        leg_ratio: leg length relative to the torso (0.75 short, 1.25 long); 0.6..1.4.
        arm_ratio: arm length (1.3 is long arms); 0.7..1.5.
        shoulder_width: shoulder breadth; 0.7..1.5.
        hip_width: pelvis breadth and leg spacing; 0.7..1.6.
        limb_thickness: girth of limbs (and, more mildly, of the torso): 0.65 skinny .. 1.8 obese.
        belly: 0 none .. 1 big belly (pushes the front of the abdomen out).
        chest: chest depth (pectorals/bust); 0.7..1.5.
        neck_length: neck length; 0.4..1.8.
    """

    height_cm: float = 172.0
    head_scale: float = 1.0
    leg_ratio: float = 1.0
    arm_ratio: float = 1.0
    shoulder_width: float = 1.0
    hip_width: float = 1.0
    limb_thickness: float = 1.0
    belly: float = 0.1
    chest: float = 1.0
    neck_length: float = 1.0

    #: Hard limits (inclusive) checked on construction.
    LIMITS: ClassVar[dict[str, tuple[float, float]]] = {
        "height_cm": (90.0, 260.0), "head_scale": (0.7, 2.0), "leg_ratio": (0.6, 1.4),
        "arm_ratio": (0.7, 1.5), "shoulder_width": (0.7, 1.5), "hip_width": (0.7, 1.6),
        "limb_thickness": (0.6, 1.9), "belly": (0.0, 1.0), "chest": (0.7, 1.5), "neck_length": (0.4, 1.8),
    }

    def __post_init__(self) -> None:
        for name, (lo, hi) in self.LIMITS.items():
            v = float(getattr(self, name))
            if not np.isfinite(v) or not lo <= v <= hi:
                raise InvalidValueError(f"BodyShape.{name} = {v!r} is outside [{lo}, {hi}]")
            setattr(self, name, v)

    def replace(self, **changes) -> "BodyShape":
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def preset(cls, name: str) -> "BodyShape":
        """One of :data:`PRESETS` by name."""
        try:
            return PRESETS[name].replace()
        except KeyError:
            raise InvalidValueError(f"unknown body preset {name!r}; presets are {sorted(PRESETS)}") from None

    @classmethod
    def random(cls, rng=None, style: str | None = None) -> "BodyShape":
        """A random shape, deterministic given ``rng`` (a ``numpy.random.Generator`` or an int seed).

        ``style=None`` samples every parameter independently over a wide range (heights 100..240 cm,
        a third of the heads cartoon-sized, skinny to obese, no belly to a big one); ``style`` naming a
        preset samples around that preset (about ±7 % on each multiplier, ±6 % on the height).
        """
        rng = np.random.default_rng(rng)
        if style is not None:
            base = cls.preset(style)
            d = {}
            for name, (lo, hi) in cls.LIMITS.items():
                v = getattr(base, name)
                if name == "belly":
                    v = v + rng.uniform(-0.1, 0.1)
                elif name == "height_cm":
                    v = v * rng.uniform(0.94, 1.06)
                else:
                    v = v * rng.uniform(0.93, 1.07)
                d[name] = float(np.clip(v, lo, hi))
            return cls(**d)
        cartoon = rng.random() < 0.3
        return cls(
            height_cm=float(rng.uniform(100.0, 240.0)),
            head_scale=float(rng.uniform(1.2, 1.8) if cartoon else rng.uniform(0.88, 1.15)),
            leg_ratio=float(rng.uniform(0.7, 0.95) if cartoon else rng.uniform(0.82, 1.22)),
            arm_ratio=float(rng.uniform(0.85, 1.35)),
            shoulder_width=float(rng.uniform(0.82, 1.35)),
            hip_width=float(rng.uniform(0.85, 1.35)),
            limb_thickness=float(np.exp(rng.uniform(np.log(0.68), np.log(1.75)))),
            belly=float(rng.beta(0.8, 1.8)),
            chest=float(rng.uniform(0.82, 1.35)),
            neck_length=float(rng.uniform(0.55, 1.5)),
        )


#: Named shapes (see :meth:`BodyShape.preset`).
PRESETS: dict[str, BodyShape] = {
    "average": BodyShape(),
    "skinny": BodyShape(height_cm=170.0, limb_thickness=0.68, shoulder_width=0.92, hip_width=0.9, belly=0.0,
                        chest=0.85, neck_length=1.15),
    "obese": BodyShape(height_cm=165.0, limb_thickness=1.7, hip_width=1.35, shoulder_width=1.12, belly=1.0,
                       chest=1.25, neck_length=0.7),
    "child": BodyShape(height_cm=105.0, head_scale=1.4, leg_ratio=0.86, arm_ratio=0.92, shoulder_width=0.9,
                       hip_width=0.92, limb_thickness=0.95, belly=0.35, chest=0.9, neck_length=0.8),
    "giant": BodyShape(height_cm=240.0, head_scale=0.88, shoulder_width=1.25, hip_width=1.15,
                       limb_thickness=1.3, belly=0.25, chest=1.2, neck_length=0.9),
    "cartoon": BodyShape(height_cm=120.0, head_scale=1.75, leg_ratio=0.75, arm_ratio=1.05, shoulder_width=0.95,
                         limb_thickness=1.1, belly=0.3, neck_length=0.8),
    "long_arms": BodyShape(height_cm=174.0, arm_ratio=1.32, shoulder_width=1.0, limb_thickness=0.85,
                           belly=0.0, leg_ratio=1.05),
    "broad": BodyShape(height_cm=188.0, shoulder_width=1.35, chest=1.35, limb_thickness=1.35, hip_width=1.05,
                       belly=0.05, neck_length=0.85),
}


# --------------------------------------------------------------------------------------------------
# Layout: joints, weighting segments and SDF primitives
# --------------------------------------------------------------------------------------------------

#: Skinning regions: name -> (primitive group, slice of the group's primitives, joints its vertices
#: may be weighted to, seam width in units of the average height). A vertex belongs to the region
#: whose primitives dominate the field there, softly across a seam of the given width. The arms take
#: their clavicle too (the root of the upper arm follows it, as a deltoid does, and folds less into
#: the torso when the arm comes down or across), and the hands are regions of their own (the palm is
#: rigid up to a narrow wrist seam, so a flat hand on the body does not sink in at the heel).
REGIONS: dict[str, tuple[str, slice, tuple[str, ...], float]] = {
    "torso": ("torso", slice(None), ("Hips", "Spine", "Spine1", "Spine2", "Neck", "LeftShoulder", "RightShoulder"),
              0.02),
    "neck": ("head", slice(0, 1), ("Neck",), 0.015),
    "skull": ("head", slice(1, None), ("Head",), 0.015),
    "left_arm": ("left_arm", slice(0, 2), ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand"), 0.014),
    "right_arm": ("right_arm", slice(0, 2), ("RightShoulder", "RightArm", "RightForeArm", "RightHand"), 0.014),
    "left_hand": ("left_arm", slice(2, None), ("LeftHand",), 0.01),
    "right_hand": ("right_arm", slice(2, None), ("RightHand",), 0.01),
    "left_leg": ("left_leg", slice(None), ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase"), 0.025),
    "right_leg": ("right_leg", slice(None), ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase"), 0.025),
}
#: Blend radius of each limb into the core, and of head into torso (fractions of the unit height).
_K_TORSO, _K_HEAD, _K_NECK, _K_ARM, _K_LEG, _K_LEG_CROTCH = 0.04, 0.02, 0.03, 0.012, 0.03, 0.008
#: Minimum clear gap between the thighs just below the crotch (unit height).
_LEG_GAP = 0.022
#: Exponent of the inverse-distance skin weights.
_WEIGHT_POWER = 8.0
#: Influences kept per vertex.
_MAX_INFLUENCES = 4


@dataclass
class BodyLayout:
    """Everything :func:`make_character` builds from: joints, weighting segments, primitives (cm).

    Attributes:
        joints: (22, 3) rest joint positions.
        ends: implied end points of the leaf bones: ``"Head"``, ``"LeftHand"``, ``"LeftToeBase"``, ...
        segments: (joint index, a, b) weighting segments; each is driven by its joint.
        groups: primitive group (``torso``, ``head``, ``left_arm``, ...) -> list of (primitive, blend
            radius with the union of the previous ones); see :data:`REGIONS` for the skinning regions.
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


# --------------------------------------------------------------------------------------------------
# Meshing
# --------------------------------------------------------------------------------------------------


def _body_field(lay: BodyLayout, spacing: float):
    """The body SDF on a grid; returns (values, origin) with ``values`` (nx, ny, nz)."""
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for lst in lay.groups.values():
        for prim, _ in lst:
            a, b = prim.bounds()
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
    kmax = max([_K_TORSO * lay.scale, lay.core_k, *lay.limb_k.values()])
    band = 1.1 * kmax + 2 * spacing
    pad = 3 * spacing + 0.05 * lay.scale
    origin = lo - pad
    shape = np.ceil((hi + pad - origin) / spacing).astype(int) + 1
    fields = {}
    for name, lst in lay.groups.items():
        f = GridField(origin, shape, spacing, band)
        for prim, k in lst:
            f.add(prim, k)
        fields[name] = f.values
    core = smin_banded(fields["torso"], fields["head"], lay.core_k, band)
    body = None
    leg_k = np.interp(origin[1] + spacing * np.arange(shape[1]), *lay.leg_k)[None, :, None]
    for name, k in lay.limb_k.items():
        if name.endswith("_leg"):
            k = leg_k
        part = smin_banded(core, fields[name], k, band)
        body = part if body is None else np.minimum(body, part)
    body[body == 0.0] = 1e-9  # no vertex exactly on a grid point (degenerate triangles)
    return body, origin


def _mesh(lay: BodyLayout, spacing: float, smooth_iterations: int):
    import trimesh
    from skimage.measure import marching_cubes

    values, origin = _body_field(lay, spacing)
    verts, faces, _, _ = marching_cubes(values.astype(np.float32), level=0.0, spacing=(spacing,) * 3,
                                        allow_degenerate=False)
    mesh = trimesh.Trimesh(verts.astype(np.float64) + origin, faces.astype(np.int64), process=True)
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        parts = sorted(parts, key=lambda m: len(m.vertices), reverse=True)
        if len(parts[1].vertices) > 0.01 * len(parts[0].vertices):  # a limb came off: a layout bug
            raise RuntimeError(f"procedural body fell apart into {len(parts)} pieces of "
                               f"{[len(m.vertices) for m in parts]} vertices")
        mesh = parts[0]
    if smooth_iterations > 0:
        trimesh.smoothing.filter_taubin(mesh, lamb=0.5, nu=-0.53, iterations=smooth_iterations)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# --------------------------------------------------------------------------------------------------
# Skin weights
# --------------------------------------------------------------------------------------------------


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _skin_weights(lay: BodyLayout, verts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, 22) weights and (V,) dominant region index (into :data:`REGIONS`)."""
    V = verts.shape[0]
    nj = len(CANONICAL_JOINTS)
    # distance of every vertex to every joint's weighting segments (min over a joint's segments)
    dist = np.full((V, nj), np.inf)
    for j, a, b in lay.segments:
        dist[:, j] = np.minimum(dist[:, j], _segment_distance(verts, a, b))
    eps = 1e-3 * lay.scale
    region_names = list(REGIONS)
    # per-region weights over the region's joints
    reg_w = np.zeros((len(region_names), V, nj))
    for r, name in enumerate(region_names):
        idx = [JOINT_INDEX[n] for n in REGIONS[name][2]]
        d = dist[:, idx] + eps
        w = (d.min(axis=1, keepdims=True) / d) ** _WEIGHT_POWER
        reg_w[r][:, idx] = w / w.sum(axis=1, keepdims=True)
    # soft region membership from the distances to each region's primitives
    gd = []
    for name in region_names:
        group, sl, _, _ = REGIONS[name]
        prims = lay.groups[group][sl]
        gd.append(group_sdf([p for p, _ in prims], [k for _, k in prims], verts))
    gd = np.stack(gd, axis=1)  # (V, R)
    seam = np.array([REGIONS[n][3] for n in region_names]) * lay.scale
    rho = np.maximum(0.0, 1.0 - (gd - gd.min(axis=1, keepdims=True)) / seam) ** 2
    rho /= rho.sum(axis=1, keepdims=True)
    W = np.einsum("vr,rvj->vj", rho, reg_w)
    # keep the strongest influences
    if _MAX_INFLUENCES < nj:
        cut = -np.sort(-W, axis=1)[:, _MAX_INFLUENCES - 1: _MAX_INFLUENCES]
        W = np.where(W >= cut, W, 0.0)
    W[W < 1e-4] = 0.0
    W /= W.sum(axis=1, keepdims=True)
    W = W.astype(np.float32)
    W /= W.sum(axis=1, keepdims=True)
    return W, gd.argmin(axis=1)


# --------------------------------------------------------------------------------------------------
# Public builders
# --------------------------------------------------------------------------------------------------

#: Default grid resolution: voxels per body height.
DEFAULT_RESOLUTION = 100
#: With ``resolution=None`` a mesh whose vertex count falls outside this range is remeshed with the
#: voxel rescaled to aim at ``_TARGET_VERTICES``.
_VERTEX_RANGE, _TARGET_VERTICES = (4000, 13000), 8500


def make_character(shape: BodyShape | str | None = None, seed: int | None = 0, name: str | None = None,
                   resolution: int | None = None, smooth_iterations: int = 4) -> Character:
    """A skinned procedural character.

    Args:
        shape: a :class:`BodyShape`, a preset name, or ``None`` (average).
        seed: small secondary variations of the mesh (see :func:`body_layout`); the skeleton is
            :func:`make_skeleton` of ``shape`` whatever the seed. ``None``: none.
        name: character name (default ``"proc_<seed>"``).
        resolution: marching-cubes voxels per body height (the voxel is ``height_cm / resolution``).
            ``None`` (default): 100, and if that mesh has fewer than 4k or more than 13k vertices
            (extreme shapes) it is remeshed with the voxel rescaled to aim at about 8.5k; in practice
            every shape lands in 4k-13k vertices.
        smooth_iterations: Taubin smoothing passes after meshing (0 to keep the raw surface).

    Returns:
        A :class:`~meshret.character.Character` with one watertight mesh, (V, 22) weights and part
        labels derived from them.
    """
    if shape is None:
        shape = BodyShape()
    elif isinstance(shape, str):
        shape = BodyShape.preset(shape)
    if resolution is not None and resolution < 40:
        raise InvalidValueError(f"resolution {resolution} is too coarse; use at least 40 voxels per height")
    lay = body_layout(shape, seed)
    spacing = shape.height_cm / (resolution or DEFAULT_RESOLUTION)
    mesh = _mesh(lay, spacing, smooth_iterations)
    n = len(mesh.vertices)
    if resolution is None and not _VERTEX_RANGE[0] <= n <= _VERTEX_RANGE[1]:
        mesh = _mesh(lay, spacing * float(np.sqrt(n / _TARGET_VERTICES)), smooth_iterations)
    verts = np.asarray(mesh.vertices, dtype=np.float64)
    weights, _ = _skin_weights(lay, verts)
    skel = Skeleton.from_rest_positions(CANONICAL_JOINTS, CANONICAL_PARENTS,
                                        body_layout(shape).joints.astype(np.float32))
    return Character(
        name=name or f"proc_{seed if seed is not None else 'x'}",
        vertices=verts.astype(np.float32),
        faces=np.asarray(mesh.faces, dtype=np.int64),
        skeleton=skel,
        weights=weights,
        parts=None,
        forward=np.array([0.0, 0.0, 1.0], dtype=np.float32),
        source="procedural",
    )


def population_shapes(n: int, seed: int = 0) -> list[tuple[str, BodyShape]]:
    """The (style, shape) list :func:`make_population` builds: the presets (jittered) first, then random.

    For ``n >= 8`` the heights are adjusted, if needed, so that they span at least 0.59x .. 1.42x
    their median (the tallest is raised, the shortest lowered).
    """
    rng = np.random.default_rng([int(seed), 4242])
    names = list(PRESETS)
    out: list[tuple[str, BodyShape]] = []
    for i in range(n):
        if i < len(names):
            style = names[i]
            shape = BodyShape.random(rng, style=style) if seed else PRESETS[style].replace()
        else:
            style = "random"
            shape = BodyShape.random(rng)
        out.append((style, shape))
    if n >= 8:
        heights = np.array([s.height_cm for _, s in out])
        med = float(np.median(heights))
        lo, hi = int(heights.argmin()), int(heights.argmax())
        if heights[hi] < 1.42 * med:
            out[hi] = (out[hi][0], out[hi][1].replace(height_cm=float(min(1.42 * med, 260.0))))
        if heights[lo] > 0.59 * med:
            out[lo] = (out[lo][0], out[lo][1].replace(height_cm=float(max(0.59 * med, 90.0))))
    return out


def make_population(n: int, seed: int = 0, resolution: int | None = None) -> list[Character]:
    """``n`` characters spanning the presets and random shapes, named ``proc_000_obese`` etc.

    Deterministic given ``seed``; with ``seed == 0`` the first eight are the exact presets (the
    tallest and shortest possibly re-scaled, see :func:`population_shapes`).
    """
    chars = []
    for i, (style, shape) in enumerate(population_shapes(n, seed)):
        chars.append(make_character(shape, seed=seed * 1000 + i, name=f"proc_{i:03d}_{style}",
                                    resolution=resolution))
    return chars
