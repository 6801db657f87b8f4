description: >-
  The fine5_reward2mm row with the obstacle offset features (obstacle_fine_scale 0.01): tanh of
  the offsets from the tool tip, the wrist and 5 points along the rail to each obstacle's
  nearest point, on a 1 cm scale, so the networks resolve the millimetres between a carried rail
  and an obstacle that the state's centroids give only on the workspace's scale.
extends: ddpg_her_demos_fine5_reward2mm.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_obsfeat
obstacle_fine_scale: 0.01
