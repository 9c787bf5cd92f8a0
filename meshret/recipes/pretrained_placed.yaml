_base_: pretrained_teacher
description: >-
  The light network with the arm placement as its output stage (meshret_light_placed, issue 14):
  the network's arm residual, then the placement's contact transfer and two-bone solve
  (meshret.nets.arm_placement, differentiable), trained through the stage on the teacher pairs of
  pretrained_teacher. Students trained without the stage learn one average arm correction and leave
  the hands off the source's contacts; with it, the hands are placed per frame by geometry and the
  residual learns where the placement should start from (elbows and shoulders out of the body). Only
  the contact transfer runs inside (push false): it reads the posed sensors alone, so 30-frame
  training windows and a whole clip at inference compute the same function. Start from the bundled
  weights (init_weights=pretrained): the untrained residual is then the bundled network's. Measured
  (README, "The placement as the network's output stage"; 1,019 batches, 50 min from the bundled
  weights): on the held-out real pairs contact error 0.35x Copy (median) but penetration 0.99x and
  jitter 1.06x, 0 of 12 pairs meeting the bar; about 600 frames/s on 2 threads. Not the bundled model.
model:   # the bundled network's sizes (a new type replaces the node, it does not merge into it)
  type: meshret_light_placed
  d_model: 64
  layers: 2
  heads: 4
  ff: 128
  widths: [16, 32, 64]
  dropout: 0.0
  placement: {push: false}
  layout: ${layout}   # the stage reads the recipe's own sensor layout's contact groups
