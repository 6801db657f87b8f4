algo: ddpg_her
env_id: RlmanRetrieveRailKidney-v1
label: ddpg_her_demos+curriculum_forward_stable_horizon_layernorm
description: 'The curriculum_forward_stable_horizon row (ddpg_her_demos_curriculum_forward_stable_horizon.yaml)
  with a LayerNorm after each hidden layer of the critic, the one change. Every kidney
  row from demos so far swings between epoch tests: the horizon row''s seeds went
  from 0.40-0.60 to 0.00-0.05 and back within 20k steps, in many 0.00s with the rail
  left where it starts in every episode (the mean final distance its initial 0.115
  m), so where a run stops decides its figure more than how far it has learned. A
  policy that forgets the approach it had is one that chases a critic overrating actions
  away from the data; with layer-normalised features a critic cannot extrapolate to
  such values (RLPD, Ball et al. 2023)'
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
demos: demos/RlmanRetrieveRailKidney-v1/scripted_horizon/trajectory.h5
epoch_episodes: 100
eval_episodes: 20
final_eval_episodes: 100
goal_fine_scale: 0.01
continue_from_label: null
report: true
td3: false
critic_layer_norm: true
lr: 0.001
batch_size: 256
demo_batch_size: 128
bc_weight: 1.0
q_filter: true
gamma: 0.98
tau: 0.01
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
curriculum_final_prob: 0.5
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
seed: 1
config_file: baselines/configs/RlmanRetrieveRailKidney-v1/ddpg_her_demos_curriculum_forward_stable_horizon_layernorm.yaml
