_base_: proximal_100
description: "The cls ablation: nearest target sensors only (proximal ratio 100 %; the proximal_100 recipe)."
