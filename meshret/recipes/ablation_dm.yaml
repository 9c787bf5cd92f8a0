_base_: meshret
description: "The dm ablation - a distance-matrix field and loss instead of the DMI field and its cosine loss."
field: {type: distance_matrix, L: 20, proximal_ratio: 0.5, clean: false}
losses:
  dmi: null                      # the cosine DMI loss is replaced by ...
  dm: {type: dm, weight: 5.0}    # ... the distance-matrix loss, under its own key
