_base_: meshret
description: >-
  The bundled CPU model (meshret_light). The paper's network trained on this CPU stays at Copy: its
  cosine DMI loss is already about -0.97 at Copy, and the zero-initialised head never leaves the
  reconstruction optimum. This recipe trains a light network that reads the Copy pose's own field
  beside the source's and corrects the eight arm joints only, on the terms that make --refine work
  (push-out, kept contacts, hand placement, smooth corrections), so one pass does what the optimiser
  does in minutes. Real characters and clips from ../shared/data (Mixamo, Bandai as unpaired sources)
  with the procedural bodies; Mutant and Goblin_D_Shareyko and three Mixamo clips held out.
  At inference the arm placement runs after it (model.output_placement; --no-place-arms leaves it out),
  first low-passing the network's residual on Copy over 3 frames (residual_sigma: the latents on every
  3rd frame, interpolated linearly, put a 3-frame zigzag in the wrists' acceleration), then placing the
  hands from Copy's arms where the source's hand is near its body (copy_near_contacts) and
  never sinking an arm much deeper than Copy does (sink_guard), then taking each arm back towards
  Copy's only as far as it takes to have at most 5 % more of its samples inside the body than Copy's
  (sink_share_search), and last turning the arms back towards Copy's only as far as it takes for the
  hands to point (to the head, to each other) within 0.01 of Copy's agreement with the source
  (direction_search; half of that turn where a hand holds a source contact, along a path continuous in
  time, the wrists on the straight line between the two arms': position_blend): held-out penetration
  0.65x Copy and contact error 0.60x pooled over the 12 pairs, kept contacts 0.476 against Copy's 0.415,
  hand cosine 0.902 against 0.862, jitter 0.997x; the network alone 0.96x and 1.16x. The elbow's swivel about the
  shoulder -> wrist-goal axis is low-passed over 4 frames (swivel_sigma), where the turn back
  finds an arm straight its elbow hint comes from the placed arm (straight_hint), and every solve eases
  the last 5 % of the reach in (soft_reach: a goal coming back within reach of a straight arm otherwise
  snaps the elbow out in one frame). On sets of 32 pairs of
  Bandai clips (the first, where these options were chosen: 0.74x, 0.33x, jitter 1.017x, hand cosine
  0.899 against 0.900; the second: 0.60x, 0.30x, 1.020x, hand cosine 0.905 against 0.891; the third:
  0.50x, 0.52x, jitter 1.062x, failing the 1.05x, 0.952 against 0.948; a fourth: 0.56x, 0.52x,
  jitter 1.048x; a seventh, of waves: 0.60x, 0.37x, jitter 1.092x, failing it; README "Its output stage"). At inference
  the latents are computed on every 3rd frame (model.feature_stride) and interpolated: the same scores
  on the seen pairs, about 1.7x faster.
seed: 0
data:
  dataset:
    type: combined
    parts:
      - {type: procedural, n_characters: 24, variations: 2, seed: 0, workers: null}
      - type: mixamo_folder
        root: ${oc.env:MESHRET_SHARED_DATA,../shared/data}/mixamo
      - type: bvh_clips
        root: ${oc.env:MESHRET_SHARED_DATA,../shared/data}/bvh/bandai/dataset-1
        performers: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
  split:
    unseen_characters: [Mutant, Goblin_D_Shareyko, proc_020_random, proc_021_random, proc_022_random, proc_023_random]
    unseen_motions: [Angry, Gangnam Style, Salsa Dancing, arms_crossed_01, hand_on_chest_01, clap_01, scratch_head_01]
    seed: 0
  window: 30
  batch_size: 32
  p_same: 0.2
  epoch_length: 3200
  val_per_split: 32
layout: {type: paper}
field: {type: dmi, L: 4, proximal_ratio: 0.75, groups: {left_arm: [right_arm, head, torso], right_arm: [left_arm, head, torso]}}
model:
  {type: meshret_light, d_model: 64, layers: 2, heads: 4, ff: 128, widths: [16, 32, 64], dropout: 0.0,
   # the arm placement run after the network over the whole clip at inference (no weights, not trained
   # through; meshret.nets.arm_placement): where the source's hand is near its body the arms are placed
   # from Copy's (the network's residual kept away from contacts), hands on the source's contacts held
   # 3 frames and at least 0.5 arm radii above the body, a sunk source hand mirrored outside, three
   # passes of push-out from the target's distance grid on every 3rd frame; then an arm that ends up
   # deeper in the body than Copy's (2 cm more on average over its samples) goes back to Copy's, and last
   # each arm goes back towards Copy's by the least of 0, 1/4, ..., 1 of the way that leaves at most 5 %
   # more of its samples inside the body than Copy's; last, the arms go back towards Copy's by the least
   # shares that leave the hands pointing (to the head, to each other) at most 0.01 (cosine) further from
   # the source's directions than Copy's, half of that share where the hand holds a source contact, along
   # a path continuous in time (continuous_blend: no swap of the hand half-way between a contact-placed
   # arm and Copy's far from it), the wrists then put on the straight line between the two arms' wrists
   # (position_blend: where the rotation path must go back the shorter way round the wrist does not swap
   # sides; the elbow keeps that path's swivel, low-passed). Each pass's elbow hints have
   # their swivel about the shoulder -> wrist-goal axis low-passed over 4 frames (swivel_sigma), so a
   # bent arm does not flip its elbow round that axis from one frame to the next, and every solve eases the
   # last 5 % of the arm's reach in (soft_reach), so an arm leaving full extension does not snap its elbow
   # out in one frame. README "Its output stage"
   output_placement: {push: true, mirror: true, contact_margin: 0.5, passes: 3, max_push: 0.35, stride: 3,
                      arm_samples: 128, copy_near_contacts: 1.0, contact_hold: 3, sink_guard: 2.0,
                      sink_share_search: 0.05, direction_search: 0.01, direction_spares_contacts: 0.5,
                      continuous_blend: true, position_blend: true, swivel_sigma: 4, straight_hint: 3,
                      residual_sigma: 3, soft_reach: 0.05},
   # inference only: the per-frame latents on every 3rd frame, interpolated between (the temporal head on
   # every frame); on the 32 seen pairs the same scores as every frame, about 1.7x faster end to end
   feature_stride: 3}
discriminator: {type: temporal_conv, channels: 16, layers: 1}
losses:
  rec: {type: rec, weight: 0.5}
  dmi: {type: dmi, weight: 0.0}
  adv: {type: adv, weight: 0.0}
  ef: {type: ef, weight: 0.0}
  penetration: {type: penetration, weight: 20.0, margin: 0.5}
  surface_penetration: {type: surface_penetration, weight: 60.0, margin: 0.5, reach: 4.0}
  contact: {type: contact, weight: 6.0}
  hand_placement: {type: hand_placement, weight: 20.0}
  smooth: {type: smooth, weight: 200.0}
  ground_truth: {type: ground_truth, weight: 40.0}
samples: {n_arm: 128, n_body: 448, seed: 0}   # surface samples the push-out term reads
samples_frame_stride: 2
optim: {lr: 1.0e-3, disc_lr: 1.0e-4, grad_clip: 1.0}
trainer: {max_epochs: 20, max_time: "00:01:55:00", log_every_n_steps: 10}   # at most 2 hours on a 2-core CPU
checkpoint: {every_n_train_steps: 50, save_last: true}
threads: 2
