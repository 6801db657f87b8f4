description: >-
  The best60k_avg001 row whose training reward charges a step that holds the rail by a post
  other than its grasp site 1 + 1 (other_post_penalty 1; the one change), relabelled goals too,
  so a carry by another post never pays what the carry by the site does.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k_avg001.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k_avg001_otherpost1
other_post_penalty: 1.0
