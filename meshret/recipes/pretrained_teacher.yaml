_base_: pretrained
description: >-
  The bundled recipe (pretrained) taught by the optimiser (issue 14): teacher pairs (refined_pairs,
  meshret.teacher) put the seen real clips on seen characters through the arm placement and 80
  refinement steps (153 pairs, about 16 minutes on a 2-core CPU the first time, then cached), and
  those motions are the ground truth of the items that draw them (p_teacher 0.9, ground_truth weight
  300); the contact and hand-placement terms are weaker than pretrained's, since on noisy sources they
  pull the hands back into the body. Held out as in pretrained: Mutant, Goblin_D_Shareyko and three
  Mixamo clips are never a teacher's source or target. Measured (README, "Learning from the
  refinement"): on the procedural unseen split its MSE is 0.71x Copy's (pretrained 0.86x), but on the
  held-out real pairs it does not beat Copy (median penetration 0.94x, contact error 1.38x), so it is
  not the bundled model. That run started from the bundled weights (init_weights): 4.5 epochs with
  contact weight 1 and hand placement 5, then 7 with the weights here (picked by validation MSE).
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
      # teacher pairs (meshret.teacher): seen real clips on seen characters, placed and refined (the
      # arm placement, then 80 refinement steps), the items' ground truth the network learns to match
      - type: refined_pairs
        sources: ["*mixamo*"]
        performers: [Mousey, Sporty_Granny]
        targets: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
        exclude_motions: ${data.split.unseen_motions}
        per_clip: 3
        steps: 80
        place_arms: true
      - type: refined_pairs
        sources: ["*bandai*"]
        performers: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
        targets: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan,
                  proc_002_obese, proc_003_child, proc_004_giant, proc_005_cartoon]
        exclude_motions: ${data.split.unseen_motions}
        max_clips: 60
        per_clip: 2
        steps: 80
        place_arms: true
  p_teacher: 0.9   # a clip with teacher pairs takes one of their targets this often
losses:
  contact: {type: contact, weight: 4.0}
  hand_placement: {type: hand_placement, weight: 10.0}
  ground_truth: {type: ground_truth, weight: 300.0}
