description: >-
  The obstacle-offset-feature row (ddpg_her_demos_fine5_reward2mm_obsfeat.yaml) with a mild
  collision penalty: a colliding training step costs 1.5 instead of 1 (collision_penalty 0.5;
  4, without the features, stopped the learning).
extends: ddpg_her_demos_fine5_reward2mm_obsfeat.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_obsfeat_c05
collision_penalty: 0.5
