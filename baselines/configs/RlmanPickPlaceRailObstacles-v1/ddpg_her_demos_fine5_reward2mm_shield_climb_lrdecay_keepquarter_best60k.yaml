description: >-
  The lrdecay_keepquarter row (60k steps, the learning rate falling from 1e-3 to 1e-4 over them)
  with keep_best and 50-episode epoch tests: the final test judges the epoch whose test had the
  most successes. The 120k keep_best runs kept epochs at 35-40k at three of four seeds and fell
  after them; the 60k runs' epoch tests swing between 0.55 and 0.90 from 30k steps on.
extends: ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k
eval_episodes: 50
keep_best: true
