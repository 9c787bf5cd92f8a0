_base_: pretrained
description: >-
  The bundled network with a second head whose output is a displacement, solved by two-bone IK
  (meshret_light_ik, meshret.nets.light_ik): per side, where the wrist moves and where the elbow leans,
  in the hips' frame over the target's hip height, then the output stage's analytic solve (bone lengths
  and the hands' global orientation kept). The bundled residual on the arm rotations must learn the
  inverse of each body's arm kinematics to put a hand on a body sensor, and on bodies unlike its
  training characters that inverse reaches through the torso; a displacement is close to linear in the
  field's pair vectors on any body. From the bundled weights (the new head at zero: the bundled output
  exactly), the push-out read from each target's distance grid (grid_penetration 240, as
  pretrained_grid) instead of the two tangent-plane proxies, lr 3e-4, the checkpoint by the procedural
  unseen x unseen validation MSE. Tried, not the bundled model (README "A displacement head solved by
  IK"): 600 batches in 19 minutes on 2 threads, epoch 3 (validation MSE 0.0395 against 0.0421 for
  pretrained_grid), the network alone 0.75x Copy's penetration on the held-out pairs at contact error
  1.45x, 1.17x on the glTF characters and the FBX ones (pretrained_grid 0.76x at 1.20x, 1.24x, 1.18x);
  through the output stage 0.67x, 0.69x, 1.00x (shipped 0.65x, 0.67x, 0.93x).
init_weights: pretrained
model:
  # the bundled recipe's network and output stage (recipe pretrained) with the displacement head
  {"type": "meshret_light_ik", "d_model": 64, "layers": 2, "heads": 4, "ff": 128, "widths": [16, 32, 64], "dropout": 0.0, "output_placement": {"push": true, "mirror": true, "contact_margin": 0.5, "passes": 3, "max_push": 0.35, "stride": 3, "arm_samples": 128, "copy_near_contacts": 1.0, "contact_hold": 3, "sink_guard": 2.0, "sink_share_search": 0.05, "direction_search": 0.01, "direction_spares_contacts": 0.5, "continuous_blend": true, "position_blend": true, "swivel_sigma": 4, "straight_hint": 3, "residual_sigma": 3, "soft_reach": 0.05}, "feature_stride": 3}
losses:
  penetration: {type: penetration, weight: 0.0}
  surface_penetration: {type: surface_penetration, weight: 0.0}
  grid_penetration: {type: grid_penetration, weight: 240.0, margin: 0.5}
optim: {lr: 3.0e-4, disc_lr: 1.0e-4, grad_clip: 1.0}
trainer: {max_epochs: 6, max_time: "00:00:25:00", log_every_n_steps: 10}
