"""The procedural generator: skinned bodies performing contact-rich actions, the embedded default dataset.

Modules, in the order the data flows: :mod:`.sdf` (signed-distance primitives, smooth unions),
:mod:`.shapes` (body proportions, presets), :mod:`.layout` (a shape's joints and primitives),
:mod:`.bodies` (watertight meshes, skin weights, characters), :mod:`.actions` (the action library in
body-relative terms), :mod:`.body_model` (a body prepared for solving), :mod:`.solve` (hand goals ->
arm rotations on a body's own mesh), :mod:`.synth` (keyframes -> a 30 fps motion), :mod:`.build` (the
dataset: every action on every body, checked, cached on disk). The training pipeline that reads the
dataset is :mod:`meshret.data` (the ``procedural`` dataset type of :mod:`meshret.data.library`).

Nothing is imported here, so ``import meshret.procedural.bodies`` stays light.
"""
