"""Reader of skinned glTF 2.0 characters and their animations (``.glb`` and ``.gltf``).

What is read
    * the rig: the union of the joints of *all* skins (joints shared by several skins, such as a
      visor skin on the head, are one joint), ordered parents first (depth-first over the node
      tree); a node above the joints that is not a joint itself (an ``Armature`` or ``Character``
      node) is no joint, but its transform is part of every joint's world transform;
    * the character: every skinned triangle primitive of the scene, merged into one mesh (vertices
      concatenated, faces offset), its ``JOINTS_n``/``WEIGHTS_n`` sets scattered into one ``(V, J)``
      weight matrix over the merged rig and renormalised to sum 1;
    * animations: node TRS channels (``LINEAR`` with slerp for rotations, ``STEP``, ``CUBICSPLINE``
      Hermite splines), sampled at a fixed frame rate; nodes without a channel keep their rest TRS.

Bind pose and the space of the mesh
    glTF skinning is ``v' = Σ_j w_j · G_j · IBM_j · v`` with ``G_j`` the joint's world transform and
    ``IBM_j`` its inverse bind matrix. The bind (rest) world transform of a joint is therefore
    ``B_j = M · IBM_j⁻¹`` and the rest vertex is ``M · v``, where ``M`` maps the mesh's vertex space to
    the world. Exporters disagree on ``M``: older ones (``blendergltf``, Soldier.glb, three.js
    examples) store vertices and bind matrices in the *skinned mesh node's* space, ``M`` = the mesh
    node's world transform (what three.js and the Blender importer do); Blender's current exporter
    (Ely.glb, Mannequin.glb) stores them in *world* space and parents the mesh node under a scaled
    ``Armature`` node whose transform must then be ignored (the glTF specification's rule). For every
    skin both candidates are tried and the one whose bind transforms agree with the node tree's rest
    transforms is kept (the mesh node's space when both agree or neither clearly wins); the choice is
    reported per skin in ``info["skins"][k]["bind_space"]``. Either way ``G_j(t) · B_j⁻¹`` applied to
    the rest vertex reproduces the file's skinning exactly. Missing inverse bind matrices are
    identities (specification).

Units (centimetres, Y up)
    glTF is in metres, Y up. All node transforms (an armature node often carries a 0.01 scale and a
    ±90° rotation about X) are applied first; the result is then multiplied by :data:`UNIT_SCALE`
    (100) -- unless the file is clearly in centimetres already, which is decided by the extent of the
    bind-pose skinned mesh in world units (its largest bounding-box side; the joints' extent when
    there is no mesh): more than :data:`CM_THRESHOLD` (20) units means centimetres (no person is
    20 m tall; few are 20 cm), and no scaling is done. A figure that rule reads outside 50-800 cm
    across is taken to be in the wrong unit (FBX files through Blender, ``../shared/data/fbx``, come
    out 10x off either way) and is scaled by the power of ten nearest 170 cm, with a warning
    (:func:`meshret.io.gltf.rig.unit_for_extent`). Joint frames are made rigid: the (uniform)
    scale of a world joint transform is removed and its translation converted to cm. The skinning
    matrices ``G(t)·B⁻¹`` are unchanged by this as long as a joint's world scale is the same at rest
    and in the animation (the scale cancels). :func:`meshret.io.gltf.writer.write_gltf_animation`
    writes metres without scale nodes, so its files come back in cm exactly.

Modules, in the order the data flows: :mod:`.transforms` (TRS, rigid frames), :mod:`.accessors`
(typed views of the buffers), :mod:`.document` (parsing, buffers, node tree), :mod:`.rig` (merged
skins, bind space, units), :mod:`.skin` (merged mesh and weights), :mod:`.character` (mapping onto
the canonical skeleton), :mod:`.animation` (sampling), :mod:`.writer` (animated GLB). Rotation maths
is :mod:`meshret.rotations`.
"""

from __future__ import annotations

# the numpy rotation helpers under their former names here (they live in meshret.rotations), the TRS
# helpers and the private entry points the tests use stay importable from meshret.io.gltf
from ...rotations import matrix_to_quaternion_np as matrix_to_quat  # noqa: F401
from ...rotations import quaternion_to_matrix_np as quat_to_matrix  # noqa: F401
from ...rotations import slerp_quaternions_np as slerp  # noqa: F401
from .animation import _sample_sampler, list_gltf_animations, read_gltf_motion, sample_gltf_animation  # noqa: F401
from .character import facing_direction, read_gltf_character
from .document import _load, read_accessor  # noqa: F401
from .rig import CM_THRESHOLD, UNIT_SCALE, read_gltf_rig
from .skin import GltfSkin, read_gltf_skin
from .transforms import decompose_trs, rigid_cm, trs_matrix  # noqa: F401
from .writer import M_PER_CM, write_gltf_animation

__all__ = [
    "read_gltf_rig", "read_gltf_character", "read_gltf_skin", "list_gltf_animations", "read_gltf_motion",
    "sample_gltf_animation", "read_accessor", "facing_direction", "GltfSkin", "UNIT_SCALE", "CM_THRESHOLD",
    "write_gltf_animation", "M_PER_CM",
]

