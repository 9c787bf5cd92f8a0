# The proximal-ratio study (Figure 6): the share of the L target sensors per body part that are the
# nearest (the rest are the farthest), from 100 % to 0 %, compared on the contact error.
#
# Locally (no server; runs offline in one W&B group "proximal_ratio"):
#   meshret sweep proximal_ratio [key=value ...]      # --dry-run prints the commands
# With a W&B server, the same file works unchanged: `wandb agent` passes the parameters as
# key=value items through ${args_no_hyphens}, which is how `meshret fit` takes recipe keys:
#   wandb sweep meshret/sweeps/proximal_ratio.yaml && wandb agent <entity>/<project>/<sweep id>
# (there, add logger.type=wandb to the command to log through the agent's run).
# (`command:` is a block list: in a YAML flow list [...], ${...} would read as a mapping.)
name: proximal_ratio
description: "DMI proximal ratio 100 / 75 / 50 / 25 / 0 % (proximal_50 is meshret; ablation_cls and ablation_far are 100 and 0)."
program: meshret
method: grid
metric:
  name: val/contact_error
  goal: minimize
parameters:
  recipe:
    values: [proximal_100, proximal_75, proximal_50, proximal_25, proximal_0]
command:
  - meshret
  - fit
  - ${args_no_hyphens}
