"""Networks of MeshRet: PointNet encoders, motion encoder, retargeting transformer, discriminator.

Registered names: ENCODERS ``geometry_pointnet``, ``dmi_pointnet``, ``motion_mlp``,
``meshret_transformer``, ``meshret`` (the whole :class:`MeshRetNet`), ``dmi_light`` and ``meshret_light`` (the CPU network of
:mod:`meshret.nets.light`), ``meshret_light_placed`` (it with the arm placement as its output stage,
:mod:`meshret.nets.placed`), ``meshret_light_after_stage`` and ``meshret_light_two_pass`` (two passes,
:mod:`meshret.nets.two_pass`), ``meshret_light_ik`` (a displacement head solved by two-bone IK,
:mod:`meshret.nets.light_ik`); DISCRIMINATORS
``temporal_conv``.
"""

from .pointnet import PointNet, SemanticEmbedding, masked_max, sinusoidal_encoding  # noqa: F401
from .geometry import GeometryEncoder  # noqa: F401
from .dmi_encoder import DMI_GROUPS, DMIEncoder  # noqa: F401
from .motion_encoder import MotionEncoder  # noqa: F401
from .transformer import RetargetTransformer, alignment_mask  # noqa: F401
from .discriminator import TemporalConvDiscriminator  # noqa: F401
from .retargeter import MeshRetNet, retarget_root  # noqa: F401
from .light import LightPairEncoder, LightRetargeterNet  # noqa: F401
from .placed import PlacedLightRetargeterNet  # noqa: F401
from .after_stage import AfterStageLightRetargeterNet  # noqa: F401
from .two_pass import TwoPassLightRetargeterNet  # noqa: F401
from .light_ik import IKLightRetargeterNet  # noqa: F401

__all__ = ["PointNet", "SemanticEmbedding", "masked_max", "sinusoidal_encoding", "GeometryEncoder", "DMIEncoder",
           "DMI_GROUPS", "MotionEncoder", "RetargetTransformer", "alignment_mask", "TemporalConvDiscriminator",
           "MeshRetNet", "retarget_root", "LightPairEncoder", "LightRetargeterNet",
           "PlacedLightRetargeterNet"]
