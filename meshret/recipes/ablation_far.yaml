_base_: proximal_0
description: "The far ablation: farthest target sensors only (proximal ratio 0 %; the proximal_0 recipe)."
