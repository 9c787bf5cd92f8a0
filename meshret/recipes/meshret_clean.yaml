_base_: meshret
description: "MeshRet for noisy sources - clean DMI targets (sinking pairs become contact pairs) and a penetration term."
field: {type: dmi, clean: true}
losses:
  penetration: {type: penetration, weight: 1.0}
