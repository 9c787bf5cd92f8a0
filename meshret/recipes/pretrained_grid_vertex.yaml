_base_: pretrained_grid
description: >-
  Tried, not the bundled model (README "More body shapes"): pretrained_grid with its arm samples drawn over the arm vertices instead of by area
  (samples.arm_by: vertex, meshret.sensors.samples): the penetration metric counts arm vertices, and on
  most rigs the hands carry far more of them than of the arms' area (Mousey 85 % of the vertices on 43 %
  of the area, the FBX SPY 69 % on 33 %, the glTF Soldier 66 % on 19 %), so the push-out read from the
  distance grid on area samples lets a hand sink that the metric, and a viewer, sees. 600 batches took
  20 minutes on 2 threads; epoch 3 by the procedural unseen x unseen validation MSE (0.0428). Network alone
  against Copy: held-out 0.66x penetration but 1.68x contact error; glTF 1.13x, 0.67x; FBX targets 1.05x,
  0.59x (the grid-240 control 0.76x/1.20x, 1.24x/0.61x, 1.18x/0.61x): the lowest penetration of any run,
  paid for in contacts; through the output stage 0.66x, 0.69x, 0.99x (shipped 0.65x, 0.67x, 0.93x).
samples: {n_arm: 128, n_body: 448, seed: 0, arm_by: vertex}
