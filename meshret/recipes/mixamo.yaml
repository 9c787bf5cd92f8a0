_base_: meshret
description: "Real Mixamo folder layout (characters/*.npz, motions/<Character>/*.bvh); give data.dataset.root on the command line."
data:
  dataset:
    type: mixamo_folder
    root: ???
  split:
    unseen_characters: [Mutant, Goblin_D_Shareyko]
    unseen_motions: [Gangnam Style, Salsa Dancing]
    seed: 0
