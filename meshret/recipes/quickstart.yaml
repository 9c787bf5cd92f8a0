_base_: meshret
description: "Small and fast - the embedded default (12 bodies x 2 variations), 8 epochs of 40 batches; 25-80 minutes with the dataset build on a shared 2-core CPU."
data:
  dataset: {type: procedural, n_characters: 12, variations: 2, seed: 0, workers: null}
  batch_size: 8
  epoch_length: 320
  val_per_split: 12
layout: {type: phi_half}        # 144 sensors: 4x fewer DMI pairs than the paper's 288
field: {type: dmi, L: 8, proximal_ratio: 0.5}
model:
  type: meshret
  d_model: 64
  layers: 2
  heads: 4
  ff: 128
  pointnet_layers: 3
  dropout: 0.0
  dmi: {type: dmi_pointnet, widths: [32, 32, 64]}
discriminator: {type: temporal_conv, channels: 64, layers: 2}
optim: {lr: 1.0e-3, disc_lr: 1.0e-4}
trainer: {max_epochs: 8}
threads: 2
