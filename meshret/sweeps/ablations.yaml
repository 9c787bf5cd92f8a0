# The paper's ablations (Table 3): one run per recipe, compared on the contact error.
#
# Locally (no server; runs offline in one W&B group "ablations"):
#   meshret sweep ablations [key=value ...]      # --dry-run prints the commands
# With a W&B server, the same file works unchanged: `wandb agent` passes the parameters as
# key=value items through ${args_no_hyphens}, which is how `meshret fit` takes recipe keys:
#   wandb sweep meshret/sweeps/ablations.yaml && wandb agent <entity>/<project>/<sweep id>
# (there, add logger.type=wandb to the command to log through the agent's run).
# (`command:` is a block list: in a YAML flow list [...], ${...} would read as a mapping.)
name: ablations
description: "MeshRet and its ablations: nearest sensors only (cls), farthest only (far), distance matrix (dm), phi-half, l-half."
program: meshret
method: grid
metric:
  name: val/contact_error
  goal: minimize
parameters:
  recipe:
    values: [meshret, ablation_cls, ablation_far, ablation_dm, ablation_phi, ablation_l]
command:
  - meshret
  - fit
  - ${args_no_hyphens}
