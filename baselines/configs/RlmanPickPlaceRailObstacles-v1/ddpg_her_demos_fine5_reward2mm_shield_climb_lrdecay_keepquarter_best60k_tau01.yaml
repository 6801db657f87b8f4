description: >-
  The best60k row with target networks that follow five times slower (tau 0.01, not 0.05; the one
  change), which steadied the kidney's forward stage. Its four seeds reach 0.82, 0.66, 0.71 and 0.64
  on test (the best60k row: 0.71, 0.71, 0.73, 0.70): the placements 3-6 mm off fall from 42 to 13 of
  400 and the episodes that end without the rail rise from 17 to 42.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k_tau01
tau: 0.01
