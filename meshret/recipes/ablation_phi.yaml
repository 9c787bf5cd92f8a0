_base_: meshret
description: "The phi-half ablation - half the ray directions (phi in {0, pi}): 144 sensors."
layout: {type: phi_half}
