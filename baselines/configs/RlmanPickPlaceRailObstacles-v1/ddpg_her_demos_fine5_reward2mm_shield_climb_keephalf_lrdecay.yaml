description: >-
  The keephalf row (HER keeps the goal's conditions in half of its relabelled goals) with the
  learning rate falling linearly from 1e-3 to 1e-4 over the 60k steps (lr_final), as in the
  lrdecay row.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_keephalf.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_keephalf_lrdecay
lr_final: 1.0e-4
