_base_: pretrained
description: >-
  The bundled network's sizes trained through the whole output stage (issue 14): the light network's
  arm residual, then the arm placement the bundled model runs at inference (contact transfer, mirrored
  sunk hands, three passes of push-out), and the losses read the placed pose. The residual starts at
  zero (Copy through the stage). In training the push-out reads each target's surface samples (the body
  samples' tangent planes: a batch of many targets has no single distance grid); at inference the
  target's distance grid, as the bundled model. Measured (2,000 batches, 81 min, 2 threads), network
  and stage against Copy: 32 seen pairs penetration 0.80x, contact error 0.45x, kept 0.431 (Copy 0.287),
  jitter 1.057x; held-out 12 pairs 0.72x, 1.14x, 0.387 (Copy 0.415), 1.068x, 1 of 12 pass. Worse than
  the bundled network (seen 0.82x, 0.39x, 0.465, 1.022x) and than Copy through the same stage, so not
  the bundled model: the residual learns to move the arms before the stage and the stage does not undo
  it (README "Trained through the whole output stage").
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
