# meshret fit recipe=examples/meshret-plugin-example/recipes/quickstart_dense_arms.yaml
# (needs the plugin installed: pip install -e examples/meshret-plugin-example)
_base_: quickstart
description: "Quickstart with the example plugin: dense_arms sensors and a hand_speed loss."
layout: {type: dense_arms}
losses:
  hand_speed: {type: hand_speed, weight: 0.5}
