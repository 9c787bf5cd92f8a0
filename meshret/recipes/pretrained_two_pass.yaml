_base_: pretrained
description: >-
  Two passes of the bundled network (meshret_light_two_pass, issue 14): pass 1 is the bundled network,
  frozen; pass 2, started from the same weights with its head zeroed (untrained it is pass 1 exactly),
  reads the first pass's output pose on the target (its posed sensors, its field on the source's pairs,
  each pair's height above the target's surface: negative where an arm of pass 1's output is inside the
  body) and corrects its eight arm joints, trained on the bundled recipe's terms. The bundled network
  never sees the pose it outputs; on bodies unlike its training characters it reaches the source's
  contacts through the torso (the network alone raises Copy's penetration on the glTF characters to
  1.42x). At inference pass 1, pass 2, then the bundled output stage (model.output_placement).
  Measured (1,000 batches, 45 min on 2 threads, epoch 8 by the procedural validation MSE; README "Two
  passes"): the network alone lowers the penetration on all three real sets (held-out 0.96x -> 0.89x
  Copy's, glTF 1.42x -> 1.32x, FBX targets 1.79x -> 1.56x) but through the stage it is the bundled
  model within 0.02 (held-out 0.66x, 0.59x, kept 0.476) and loses the FBX targets' 0.93x (1.00x);
  on the slim Mannequin both passes still pull the hands into the pelvis. Not the bundled model.

init_weights: pretrained
model:
  # the bundled recipe's network and output stage (recipe pretrained), as a second pass on the first
  {"type": "meshret_light_two_pass", "d_model": 64, "layers": 2, "heads": 4, "ff": 128, "widths": [16, 32, 64], "dropout": 0.0, "output_placement": {"push": true, "mirror": true, "contact_margin": 0.5, "passes": 3, "max_push": 0.35, "stride": 3, "arm_samples": 128, "copy_near_contacts": 1.0, "contact_hold": 3, "sink_guard": 2.0, "sink_share_search": 0.05, "direction_search": 0.01, "direction_spares_contacts": 0.5, "continuous_blend": true, "position_blend": true, "swivel_sigma": 4, "straight_hint": 3, "residual_sigma": 3, "soft_reach": 0.05}, "feature_stride": 3}
optim: {lr: 5.0e-4, disc_lr: 1.0e-4, grad_clip: 1.0}
trainer: {max_epochs: 10, max_time: "00:00:45:00", log_every_n_steps: 10}
