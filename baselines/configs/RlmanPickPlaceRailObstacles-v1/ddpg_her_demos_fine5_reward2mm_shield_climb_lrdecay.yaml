description: >-
  The shield_climb row with the learning rate falling linearly from 1e-3 to 1e-4 over the 60k
  steps (lr_final). The shield_climb runs' epoch tests swing by up to 0.3 between neighbouring
  epochs from 15k steps on, so the final policy lands anywhere in that band; smaller late updates
  should let it settle.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay
lr_final: 1.0e-4
