_base_: meshret
description: "Proximal ratio 50 % - the meshret recipe (the paper's default ratio), named for the proximal-ratio sweep."
