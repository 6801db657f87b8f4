description: >-
  The best60k row whose tests act with a running average of the actor's weights (policy_average
  0.001, about the last 1000 updates or 2500 env steps; the one change), while training explores
  with the actor itself. Its four seeds reach 0.74, 0.78, 0.76 and 0.75 on test (the best60k row:
  0.71, 0.71, 0.73, 0.70); the actors themselves at the same epochs reach 0.77, 0.79, 0.73 and 0.70,
  and at the last epoch the average holds 281 successes of 400 against the actor's 260.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k_avg001
policy_average: 0.001
