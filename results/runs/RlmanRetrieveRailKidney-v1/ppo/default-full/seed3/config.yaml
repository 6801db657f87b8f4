algo: ppo
env_id: RlmanRetrieveRailKidney-v1
label: ppo
description: PPO on the state vector, normalised dense reward, 2 subprocess envs,
  at the task's budget
seeds:
- 0
- 1
- 2
- 3
total_steps: 300000
num_envs: 2
obs_mode: state
control_mode: null
reward_mode: normalized_dense
randomization: null
volume: full
eval_volume: full
grasp_mode: null
views: endoscope
demos: null
epoch_episodes: 50
eval_episodes: 20
final_eval_episodes: 100
goal_fine_scale: 0.01
continue_from_label: null
report: true
lr: 0.0003
n_steps: 500
batch_size: 250
n_epochs: 10
gamma: 0.95
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
net_arch:
- 256
- 256
cnn: nature
threads: 1
seed: 3
config_file: baselines/configs/RlmanRetrieveRailKidney-v1/ppo.yaml
