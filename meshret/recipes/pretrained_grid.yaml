_base_: pretrained
description: >-
  Tried, not the bundled model (README "Penetration read from the distance grid"): the bundled network
  fine-tuned with its push-out read from each target's signed-distance grid (grid_penetration,
  meshret.body_sdf: the grid the output stage reads) instead of the two tangent-plane proxies, which on
  the glTF Mannequin call 12-13 % of Copy's arm samples inside where the grid finds 2.6-3.3 % (upper arms
  under the shoulders) and on Goblin_D_Shareyko miss 6-8 % that are. Weight 240 puts its gradient near
  the contact term's. From the bundled weights, lr 3e-4, the checkpoint by the procedural unseen x unseen
  validation MSE (epoch 1 of 6, 200 batches; 600 batches took 17 minutes on 2 threads): the network alone 0.76x Copy's penetration on the held-out
  pairs, 1.24x on the glTF characters and 1.18x on the FBX ones (bundled 0.96x, 1.42x, 1.79x), its contact
  error 1.20x, 0.61x, 0.61x (bundled 1.16x, 0.54x, 0.54x); through the output stage 0.65x, 0.69x, 0.99x
  (shipped 0.65x, 0.67x, 0.93x).
init_weights: pretrained
losses:
  penetration: {type: penetration, weight: 0.0}
  surface_penetration: {type: surface_penetration, weight: 0.0}
  grid_penetration: {type: grid_penetration, weight: 240.0, margin: 0.5}
optim: {lr: 3.0e-4, disc_lr: 1.0e-4, grad_clip: 1.0}
trainer: {max_epochs: 6, max_time: "00:00:25:00", log_every_n_steps: 10}
