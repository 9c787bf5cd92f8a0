_base_: meshret
description: "Proximal ratio 100 % - 100% of the L target sensors per part are the nearest, the rest the farthest."
field: {type: dmi, proximal_ratio: 1.0}
