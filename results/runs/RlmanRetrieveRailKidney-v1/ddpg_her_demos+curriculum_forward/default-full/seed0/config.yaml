algo: ddpg_her
env_id: RlmanRetrieveRailKidney-v1
label: ddpg_her_demos+curriculum_forward
description: 'The reverse curriculum (ddpg_her_demos_curriculum.yaml) judged as the
  tests judge, with a forward stage and the jaw action as a switch. Its seed-0 policy
  met the goal at some step of 0.55 of the test episodes but held it to the end in
  0.15 (20 test episodes at 166k steps): 6 of 20 ended on the site with the base normal
  11-42 deg off, 3 lost the rail after placing it, 2 stopped at the grasp site without
  grasping and 6 never went to the rail. Here a curriculum episode counts only if
  the goal is still met at its last step, the starts move back 10 steps at a time,
  once they are the demos'' initial states only 0.3 of the episodes start from a demo
  (RFCL''s forward stage: the task''s own initial states), and below 0 the jaw action
  closes the jaws fully (binary_jaw; the same stall at the site is in the PickPlaceRail
  failures, results/REPORT.md)'
seeds:
- 0
- 1
- 2
- 3
total_steps: 300000
num_envs: 1
obs_mode: state
control_mode: null
reward_mode: sparse
randomization: null
volume: full
eval_volume: full
grasp_mode: null
views: endoscope
demos: demos/RlmanRetrieveRailKidney-v1/scripted/trajectory.h5
epoch_episodes: 100
eval_episodes: 20
final_eval_episodes: 100
goal_fine_scale: 0.01
continue_from_label: null
report: true
td3: false
lr: 0.001
batch_size: 256
demo_batch_size: 128
bc_weight: 1.0
q_filter: true
gamma: 0.98
tau: 0.05
action_l2: 1.0
random_eps: 0.0
noise: 0.1
learning_starts: 1000
demo_reset_prob: 0.8
demo_curriculum: true
curriculum_step: 10
curriculum_window: 20
curriculum_threshold: 0.5
curriculum_hold: 50
curriculum_judge: end
curriculum_final_prob: 0.3
fail_ends_episode: false
reward_threshold: null
binary_jaw: true
bc_pretrain_steps: 0
n_sampled_goal: 4
train_freq: 10
gradient_steps: 4
net_arch:
- 256
- 256
- 256
threads: 1
seed: 0
config_file: baselines/configs/RlmanRetrieveRailKidney-v1/ddpg_her_demos_curriculum_forward.yaml
