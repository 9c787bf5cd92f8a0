"""Test-time refinement of a retargeted clip for one exact (source, target) pair (``--refine [N]``).

Starting from the network's output (a checkpoint) or from Copy (``--ckpt none``), Adam moves a smooth
correction of the target's local rotations — a cubic B-spline over time, knots every
``knot_spacing`` frames (:func:`spline_basis`), so it adds no frame-to-frame jitter — over the
**whole clip at every step** until the loss stops falling (relative decrease under ``tol`` over
``patience`` steps; at least ``min_steps``, at most ``max_steps``). The hips, legs and spine keep the
starting motion (the root trajectory is the explicit hip-height rule), so an upright source stays
upright exactly; the shoulders, arms, neck and head move. The terms (:data:`DEFAULT_WEIGHTS`) hold what
a viewer sees of the source:

- ``hand_dir``: the directions hand → head (each hand) and left hand → right hand, as the source's
  (``1 − cos``; the posture metric of :mod:`meshret.metrics.posture`), and ``hand_keep``, a floor:
  no frame's mean cosine more than ``hand_keep_margin`` below Copy's on that frame (squared hinge);
- ``hand_torso``: each hand's position in the chest's frame (``Spine2``), the source's scaled by the
  ratio of arm lengths, beyond a slack of ``hand_slack`` × the target's height;
- ``torso``: the hips' and spine joints' global rotations within ``torso_free_deg`` of Copy's
  (squared hinge on ``1 − cos`` of the angle): zero while the spine is fixed, it holds the lean when
  ``fixed_joints`` frees it;
- ``contact``: appendix B's contact error as a loss on the metric's sensors (``contact_layout``):
  hand/body sensor pairs in contact in the source keep their *clean* distance (a source hand sunk in
  its own body counts as touching the surface, see :func:`contact_term`), Huber beyond
  ``contact_huber`` radii (a pair Copy left far apart pulls no harder than one nearly kept, so it does not
  drag the arm into a thin body);
- ``inside``: arm vertices (every ``frame_stride``-th frame) inside the target's body are pushed out
  to ``margin`` cm beyond the surface: ``n_arm`` spread evenly over the arm and the ``n_focus`` that the
  starting motion puts inside most often (penetration sits on few vertices, the armpit's:
  :func:`~meshret.refine.terms.focus_sample`). The query is the fast signed-distance grid of
  :mod:`meshret.body_sdf` (built once per character, cached), with the body's transforms detached:
  the push moves the arm to the surface, never the body away from it;
- ``smooth`` (joint accelerations over the height) and ``curve`` (the correction's own second
  difference over its knots): positional and rotational smoothness;
- ``rec`` (distance to the starting rotations, the spine stiffer, :data:`STIFF_JOINTS`) and ``ef``
  (end effectors' global rotations as the source's): small regularisers;
- ``adaptive`` gains (on by default): on every step the push-out's weight grows by ``adapt_rate``
  while the arm's inside share (the stratified sample's estimate) is above ``inside_goal`` × the
  start's on the same frames, and the contacts' weight while their term is above ``contact_goal`` ×
  the start's; each falls back by the rate's square root once met, between 1 and ``adapt_max`` × the
  base weight. One fixed balance of push-out against contacts cannot fit both a crossed-arms clip on
  a bulky body and a clean clip on a thin one (issue 15's benchmark: 10 of 15 pairs with the best
  fixed weights, 13 with the gains up to 8×, the focused sample and the hand floor, 15 with the gains
  up to 64× and the guards). Two guards (:data:`~meshret.refine.loop.ADAPTIVE`) raise ``smooth``
  while the joints' acceleration is above ``smooth_guard`` × the start's and ``hand_keep`` while the
  frames' mean hand-direction cosine is more than ``hand_keep_margin`` below Copy's, so the goals are
  not bought with jitter or the hands' directions; while any goal or guard is missed the loop does
  not stop on a flat loss (:func:`~meshret.refine.loop.converged`);
- ``dmi``: the paper's DMI consistency with the source's cleaned field — off by default (weight 0):
  on a whole clip it costs more than all other terms together, and the explicit hand, contact and
  push-out terms carry what it did (issue 15).

Issue 15 replaced the windowed, 400-step refinement with exact winding numbers per step (104–263 s a
clip, the torso folded 90° forward on some pairs): see the README's refinement section for the figures.
At the end (``progress``) it prints penetration, kept contacts, hand-direction cosine, torso deviation
and jitter, before → after.

The package, in the order the data flows: :mod:`~meshret.refine.timeline` (the spline basis over
frames), :mod:`~meshret.refine.terms` (a pair's goals and each step's terms), :mod:`~meshret.refine.loop`
(:func:`refine_motion`, its options and summary).
"""

from .loop import DEFAULT_WEIGHTS, LEGS, ROOT, SPINE, STIFF_JOINTS, RefineOptions, converged, format_summary, refine_motion
from .terms import RefinePair, contact_term
from .timeline import slice_field, slice_selection, spline_basis

__all__ = ["DEFAULT_WEIGHTS", "LEGS", "ROOT", "SPINE", "STIFF_JOINTS", "RefineOptions", "RefinePair", "contact_term", "converged",
           "format_summary", "refine_motion", "slice_field", "slice_selection", "spline_basis"]
