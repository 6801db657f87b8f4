description: >-
  The shield_climb row with HER keeping the goal's conditions in half of its relabelled goals
  (her_keep_conditions, her_keep_share 0.5): the other half copy the future step's flags as plain
  HER does. A rail carried by another post than its grasp site is then rewarded under the goals
  that copy its grasped_at_site 0 and not under those that ask for 1, so the asked flags decide,
  while the carry is still rewarded in half of the goals. Keeping them in all of the goals
  removed most of the grasps by another post but learnt the carry more slowly
  (results/archive/README.md).
extends: ddpg_her_demos_fine5_reward2mm_shield_climb.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_keephalf
her_keep_conditions: true
her_keep_share: 0.5
