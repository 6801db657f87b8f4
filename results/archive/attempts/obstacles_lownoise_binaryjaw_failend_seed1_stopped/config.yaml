algo: ddpg_her
env_id: RlmanPickPlaceRailObstacles-v1
label: ddpg_her_demos+reset25_lownoise_binaryjaw
description: 'The PickPlaceRail recipe that meets its 0.95 target (DDPG + HER with
  the 50 shipped demos, a quarter of the episodes started from demo states, Gaussian
  noise of std 0.1 and no uniform random actions, the jaw action as a switch) on the
  obstacles, with a collision ending a training episode as it fails a test one. The
  60k row with HER''s default noise fails 0.28 of its test episodes: its exploration
  hits the obstacles on the carry'
seeds:
- 0
- 1
- 2
- 3
total_steps: 120000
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
demo_reset_prob: 0.25
demo_curriculum: false
curriculum_step: 5
curriculum_window: 20
curriculum_threshold: 0.6
curriculum_hold: 50
curriculum_judge: once
curriculum_final_prob: null
fail_ends_episode: true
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
seed: 1
config_file: baselines/configs/RlmanPickPlaceRailObstacles-v1/ddpg_her_demos_lownoise_binaryjaw.yaml
