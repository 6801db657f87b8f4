algo: ddpg_her
env_id: RlmanPickPlaceRailObstacles-v1
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k_rlpd
description: 'The best60k row with RLPD''s learner settings (Ball et al. 2023): half
  of every minibatch drawn from the demos (demo_batch_size 256 beside the agent''s
  256, against 128), a LayerNorm after each hidden layer of the critic, and twice
  the updates per env step (gradient_steps 8 every 10 steps, 0.8 per step). The best60k
  seeds agree within 0.03 at 0.71, so the choice of policy is not what is left; their
  misses are the last 3-6 mm of the placement and a grasp by another post, both where
  the scripted expert''s demos are exact (it ends a median 0.56 mm from the goal),
  so the demos'' share of the batch and the critic''s fit to them are what this row
  changes.'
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
critic_layer_norm: true
lr: 0.001
lr_final: 0.0001
batch_size: 256
demo_batch_size: 256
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
gradient_steps: 8
net_arch:
- 256
- 256
- 256
threads: 1
seed: 3
config_file: baselines/configs/RlmanPickPlaceRailObstacles-v1/ddpg_her_demos_fine5_reward2mm_shield_climb_lrdecay_keepquarter_best60k_rlpd.yaml
