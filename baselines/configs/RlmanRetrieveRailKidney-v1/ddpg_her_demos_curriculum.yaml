description: DDPG + HER with the 50 shipped demos; four fifths of the episodes start on a reverse curriculum of demo states (from the demos' ends backwards)
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+curriculum
seeds: [0, 1, 2, 3]
total_steps: 300000
demo_reset_prob: 0.8
demo_curriculum: true
curriculum_step: 5
curriculum_window: 20
curriculum_threshold: 0.5
curriculum_hold: 50
epoch_episodes: 100
# Gaussian noise only, and less of it: with HER's defaults (30 % uniform random actions, std 0.2)
# the scripted expert itself succeeds in 0 of 10 obstacle episodes (the noise on the arm keeps
# the arm off its millimetre goals); with std 0.1 and no random actions in 10 of 10 (docs/learning.md)
noise: 0.1
random_eps: 0.0
