_base_: meshret
description: "The l-half ablation - half the ray origins along each bone (l in {0, .5}): 144 sensors."
layout: {type: l_half}
