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
