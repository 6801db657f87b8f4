description: >-
  The shield_climb row with HER relabelling the goal's point only (her_keep_conditions): a
  relabelled goal still asks for the rail held at its grasp site and no collision. The shield_climb
  row's first two seeds end 39 of 200 test episodes with the grasp site placed within 6 mm of the
  goal but the rail held by another post, a goal plain HER's relabelling counts as met.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_keepcond
her_keep_conditions: true
