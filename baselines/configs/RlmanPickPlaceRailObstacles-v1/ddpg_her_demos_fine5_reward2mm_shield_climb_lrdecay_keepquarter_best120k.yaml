description: >-
  The lrdecay_keepquarter row trained for 120k steps (the learning rate falling from 1e-3 to
  1e-4 over them) with keep_best: the final test judges the epoch whose test (50 episodes, seeds
  apart from the final test's) had the most successes. The earlier rows' epoch tests swing
  between 0.5 and 0.9 from 30k steps on and their final tests follow the last epoch's, so the
  last policy is a draw from that band.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best120k
total_steps: 120000
eval_episodes: 50
keep_best: true
