algo: ddpg_her
env_id: RlmanPickPlaceRailObstacles-v1
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k
description: 'The lrdecay_keepquarter row (60k steps, the learning rate falling from
  1e-3 to 1e-4 over them) with keep_best and 50-episode epoch tests: the final test
  judges the epoch whose test had the most successes. The 120k keep_best runs kept
  epochs at 35-40k at three of four seeds and fell after them; the 60k runs'' epoch
  tests swing between 0.55 and 0.90 from 30k steps on.'
seeds:
- 0
- 1
- 2
- 3
total_steps: 60000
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
eval_episodes: 50
final_eval_episodes: 100
keep_best: true
goal_fine_scale: 0.005
obstacle_fine_scale: 0.0
obstacle_shield: 0.002
obstacle_shield_climb: true
continue_from_label: null
report: true
td3: false
critic_layer_norm: false
lr: 0.001
lr_final: 0.0001
batch_size: 256
demo_batch_size: 128
bc_weight: 1.0
q_filter: true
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
reward_threshold: 0.002
collision_penalty: 0.0
binary_jaw: false
bc_pretrain_steps: 0
n_sampled_goal: 4
her_keep_conditions: true
her_keep_share: 0.25
train_freq: 10
gradient_steps: 4
net_arch:
- 256
- 256
- 256
threads: 1
seed: 0
config_file: baselines/configs/RlmanPickPlaceRailObstacles-v1/ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k.yaml
