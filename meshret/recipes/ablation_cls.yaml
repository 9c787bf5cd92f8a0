_base_: meshret
description: "The cls ablation: nearest target sensors only (proximal ratio 100 %)."
field: {type: dmi, proximal_ratio: 1.0}
