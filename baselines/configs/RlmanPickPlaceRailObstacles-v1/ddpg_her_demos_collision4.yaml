description: >-
  The reset25 row (ddpg_her_demos.yaml) with one change: a training step that collides with an
  obstacle costs 5 (1 + collision_penalty 4) instead of the 1 that every step off the goal costs,
  in the step reward and in HER's relabelled goals; training episodes still run on past a
  collision, and tests judge success only. Ending training episodes at a collision instead (as an
  absorbing failure, fail_ends_episode) learnt nothing: 0.00 at every epoch test to 29k steps at
  two seeds, where the reset25 row reached 0.25-0.40 (results/archive/attempts/obstacles_reset25_failends_*).
  At the reset25 row's 60k steps
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+reset25_collision4
collision_penalty: 4.0
