_base_: pretrained_teacher
description: >-
  The bundled network's sizes after the output stage instead of before it (issue 14): Copy goes
  through the bundled arm placement first (model.input_placement, the options pretrained ships), and
  the light network (meshret_light_after_stage) reads the placed pose's own field and corrects its
  arms. It learns what the refinement changes on the placed pose: teacher pairs (refined_pairs with
  store_base) keep Copy through that placement beside Copy through it and 80 refinement steps, so in
  training the network starts from exactly the pose it starts from at inference (the placement is run
  once per pair on the target's distance grid, not approximated in a batch). Started from the bundled
  weights with the head zeroed (untrained it is Copy through the stage, which meets the held-out bar
  pooled); the teacher pairs as pretrained_teacher's (held-out characters and clips never used).
  Measured (1,500 batches, 47 min on 2 threads, the last checkpoint; README "After the placement"):
  on the 32 seen pairs it meets the bar pooled (penetration 0.73x Copy, contact error 0.51x, kept
  0.423 vs 0.287, jitter 1.044x), the only variant that meets the penetration there; on the held-out
  pairs it does not (0.80x, 0.93x, kept 0.403 vs 0.415; Copy through the stage 0.72x, 0.61x): it lowers
  the stage's penetration on Mutant and raises it on Goblin_D_Shareyko, a correction for the twelve
  bodies its teacher pairs land on. So not the bundled model.
model:
  type: meshret_light_after_stage
  d_model: 64
  layers: 2
  heads: 4
  ff: 128
  widths: [16, 32, 64]
  dropout: 0.0
  feature_stride: 3
  # the bundled model's output stage (recipe pretrained), run on Copy before this network
  input_placement: &stage {push: true, mirror: true, contact_margin: 0.5, passes: 3, max_push: 0.35, stride: 3,
                           arm_samples: 128, copy_near_contacts: 1.0, contact_hold: 3, sink_guard: 2.0}
init_weights: pretrained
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
      - type: refined_pairs
        sources: ["*mixamo*"]
        performers: [Mousey, Sporty_Granny]
        targets: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
        exclude_motions: ${data.split.unseen_motions}
        per_clip: 3
        steps: 80
        place_arms: *stage
        store_base: true
      - type: refined_pairs
        sources: ["*bandai*"]
        performers: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
        targets: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan,
                  proc_002_obese, proc_003_child, proc_004_giant, proc_005_cartoon]
        exclude_motions: ${data.split.unseen_motions}
        max_clips: 60
        per_clip: 2
        steps: 80
        place_arms: *stage
        store_base: true
  p_teacher: 1.0      # a clip with teacher pairs always takes one of their targets
  p_taught_clip: 0.8  # and 8 items in 10 draw such a clip (they are about 4 % of the seen clips): the
                      # placed pose is what the network starts from at inference; the rest start at Copy
trainer: {max_epochs: 15, max_time: "00:01:55:00", log_every_n_steps: 10}
