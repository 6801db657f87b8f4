description: DDPG + HER with the 50 shipped demos; four fifths of the episodes start on a reverse curriculum of demo states; a collision ends a training episode as it fails a test one
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+curriculum
seeds: [0, 1, 2, 3]
total_steps: 200000
demo_reset_prob: 0.8
demo_curriculum: true
curriculum_step: 5
curriculum_window: 20
curriculum_threshold: 0.5
curriculum_hold: 30
fail_ends_episode: true
epoch_episodes: 100
