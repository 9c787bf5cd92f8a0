_base_: pretrained
description: >-
  The bundled network's sizes trained through the whole output stage (issue 14): the light network's
  arm residual, then the arm placement the bundled model runs at inference (contact transfer, mirrored
  sunk hands, three passes of push-out), and the losses read the placed pose. The bundled network was
  trained without the stage, and the stage run after it keeps fewer contacts than Copy through the same
  stage (held-out contact error 0.90x against 0.74x): its residual fights the placement. Here the
  residual starts at zero (Copy through the stage) and learns what the stage should start from. In
  training the push-out reads each target's surface samples (the body samples' tangent planes: a
  batch of many targets has no single distance grid); at inference the target's distance grid, as the
  bundled model.
model:   # the bundled network's sizes (a new type replaces the node, it does not merge into it)
  type: meshret_light_placed
  d_model: 64
  layers: 2
  heads: 4
  ff: 128
  widths: [16, 32, 64]
  dropout: 0.0
  layout: ${layout}   # the stage reads the recipe's own sensor layout's contact groups
  # the stage inside the network in training (30-frame windows, surface samples)
  placement: {push: true, mirror: true, contact_margin: 0.8, passes: 3, max_push: 0.35, stride: 3}
  # at inference over the whole clip, on the target's distance grid (as the bundled model)
  output_placement: {push: true, mirror: true, contact_margin: 0.8, passes: 3, max_push: 0.35, stride: 3,
                     arm_samples: 128}
