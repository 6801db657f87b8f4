algo: ddpg_her
env_id: RlmanPickPlaceRailObstacles-v1
label: probe_c4_noqf
description: 'The reset25 row (ddpg_her_demos.yaml) with one change: a training step
  that collides with an obstacle costs 5 (1 + collision_penalty 4) instead of the
  1 that every step off the goal costs, in the step reward and in HER''s relabelled
  goals; training episodes still run on past a collision, and tests judge success
  only. Ending training episodes at a collision instead (as an absorbing failure,
  fail_ends_episode) learnt nothing: 0.00 at every epoch test to 29k steps at two
  seeds, where the reset25 row reached 0.25-0.40 (results/archive/attempts/obstacles_reset25_failends_*).
  At the reset25 row''s 60k steps'
seeds:
- 0
- 1
- 2
- 3
total_steps: 30000
num_envs: 1
obs_mode: state
control_mode: null
reward_mode: sparse
randomization: null
volume: full
eval_volume: full
grasp_mode: null
views: endoscope
demos: demos/RlmanPickPlaceRailObstacles-v1/scripted/trajectory.h5
epoch_episodes: 50
eval_episodes: 20
final_eval_episodes: 100
goal_fine_scale: 0.01
continue_from_label: null
report: true
td3: false
critic_layer_norm: false
lr: 0.001
batch_size: 256
demo_batch_size: 128
bc_weight: 1.0
q_filter: false
gamma: 0.98
tau: 0.05
action_l2: 1.0
random_eps: 0.3
noise: 0.2
learning_starts: 1000
demo_reset_prob: 0.25
demo_curriculum: false
curriculum_step: 5
curriculum_window: 20
curriculum_threshold: 0.6
curriculum_hold: 50
curriculum_judge: once
curriculum_final_prob: null
fail_ends_episode: false
reward_threshold: null
collision_penalty: 4.0
binary_jaw: false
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
config_file: baselines/configs/RlmanPickPlaceRailObstacles-v1/ddpg_her_demos_collision4.yaml
