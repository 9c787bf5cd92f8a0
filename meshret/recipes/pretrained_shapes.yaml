_base_: pretrained_grid
description: >-
  Tried, not the bundled model (README "More body shapes"): the bundled network fine-tuned as pretrained_grid (push-out read from each target's distance grid,
  weight 240, lr 3e-4, from the bundled weights) with 16 more training targets: the eight seen Mixamo
  characters' rest meshes thickened or thinned about their bones, twice each (reshaped: belly depth
  0.9-1.6x, belly width 0.9-1.25x, chest 0.9-1.35x deep and 0.9-1.2x wide, arms 0.85-1.3x, legs
  0.9-1.2x; skeleton and skin weights kept, so every clip plays on them). The network alone raises Copy's
  penetration on bodies unlike its training ones; this gives it more body shapes, not another loss.
  600 batches took 21 minutes on 2 threads; by the procedural unseen x unseen validation MSE the first
  100 (0.0433; it rose after). Network alone against Copy: held-out 0.80x penetration, 1.28x contact
  error; glTF 1.27x, 0.59x; FBX targets 1.23x, 0.59x (the grid-240 control 0.76x/1.20x, 1.24x/0.61x,
  1.18x/0.61x): no better on the bodies unlike the training ones.
data:
  dataset:
    type: combined
    parts:
      - {type: procedural, n_characters: 24, variations: 2, seed: 0, workers: null}
      - type: mixamo_folder
        root: ${oc.env:MESHRET_SHARED_DATA,../shared/data}/mixamo
      - type: bvh_clips
        root: ${oc.env:MESHRET_SHARED_DATA,../shared/data}/bvh/bandai/dataset-1
        performers: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
      - type: reshaped
        of: [AJ, Big_Vegas, Castle_Guard, Man, Mousey, Peasant_Man, Sporty_Granny, Warrok_W_Kurniawan]
        variants: 2
        seed: 0
