_base_: meshret
description: "The far ablation: farthest target sensors only (proximal ratio 0 %)."
field: {type: dmi, proximal_ratio: 0.0}
