description: "The paper's settings (MeshRet, NeurIPS 2024) on the embedded procedural dataset."
seed: 0
run_dir: runs
init_weights: null      # start a new run from these weights: "pretrained" (the bundled model) or a checkpoint/weights file
data:
  dataset: {type: procedural, n_characters: 24, variations: 3, seed: 0, workers: null}
  split: {unseen_characters: 0.25, unseen_motions: 0.2, seed: 0}
  window: 30            # random 30-frame windows at 30 fps
  batch_size: 32
  p_same: 0.5           # target = source character with probability 0.5
  num_workers: 0
  epoch_length: 2048    # training windows per epoch
  val_per_split: 16
layout: {type: paper}   # 18 bones x 4 l x 4 phi = 288 sensors
field: {type: dmi, L: 20, proximal_ratio: 0.5, clean: false}
model: {type: meshret, d_model: 256, layers: 8, heads: 4, ff: 256, pointnet_layers: 6, chunk_points: 262144}  # chunk_points: memory only
discriminator: {type: temporal_conv, channels: 256, layers: 3}
losses:
  rec: {type: rec, weight: 1.0}
  dmi: {type: dmi, weight: 5.0}
  adv: {type: adv, weight: 1.0}
  ef: {type: ef, weight: 1.0}
optim: {lr: 1.0e-4, disc_lr: 1.0e-4, betas: [0.9, 0.999], grad_clip: 1.0}
trainer:
  max_epochs: 36
  max_steps: -1
  accelerator: auto
  devices: 1
  num_nodes: 1
  strategy: auto
  precision: 32-true
  log_every_n_steps: 10
  check_val_every_n_epoch: 1
  limit_train_batches: 1.0
  limit_val_batches: 1.0
  fast_dev_run: false
  enable_progress_bar: true
logger: {type: csv, mode: offline, project: meshret, group: null, name: null}
checkpoint: {every_n_train_steps: 0, save_last: true, monitor: val/contact_error, mode: min}  # best + last.ckpt
# registered metrics (METRICS): validation logs those it can feed (not penetration: no meshes there);
# meshret evaluate's table columns, in this order
metrics: [mse, mse_lc, contact_error, penetration, jitter, hand_cosine, torso_deviation, torso_deviation_max]
plugins: []
threads: 0              # torch CPU threads (0: leave torch's default)
