_base_: pretrained_grid
description: >-
  pretrained_grid with its arm samples drawn over the arm vertices instead of by area
  (samples.arm_by: vertex, meshret.sensors.samples): the penetration metric counts arm vertices, and on
  most rigs the hands carry far more of them than of the arms' area (Mousey 85 % of the vertices on 43 %
  of the area, the FBX SPY 69 % on 33 %, the glTF Soldier 66 % on 19 %), so the push-out read from the
  distance grid on area samples lets a hand sink that the metric, and a viewer, sees.
samples: {n_arm: 128, n_body: 448, seed: 0, arm_by: vertex}
