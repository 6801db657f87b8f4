description: >-
  The lrdecay row with HER keeping the goal's conditions in a quarter of its relabelled goals
  (her_keep_conditions, her_keep_share 0.25); the others copy the future step's flags as plain
  HER does. Most of the lrdecay row's misses hold the rail by another post than its grasp site;
  keeping the conditions in half or all of the goals removed most of those but placed the rail
  less precisely (results/archive/README.md).
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter
her_keep_conditions: true
her_keep_share: 0.25
