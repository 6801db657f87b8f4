algo: ddpg_her
env_id: RlmanRetrieveRailKidney-v1
label: ddpg_her_demos+curriculum_forward_stable_horizon
description: 'The curriculum_forward_stable row (ddpg_her_demos_curriculum_forward_stable.yaml)
  with demos that hold the goal to the step limit. Its misses include policies that
  seat the rail and then let it slide off the curved surface (19 and 39 of 100 test
  episodes at seeds 0 and 1), and the shipped demos end 3 steps after the goal is
  first met (steps 53-68 of 200): they show the seat, not the hold that a test judges
  at its last step. The expert, stepped on to the 200 steps, holds the goal to the
  end, so these 50 demos (rlman_ms.demos.generate --hold-to-horizon, seeds from 0)
  put holding transitions into the demo buffer and curriculum starts with the rail
  seated and held; the one change'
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
seed: 2
config_file: baselines/configs/RlmanRetrieveRailKidney-v1/ddpg_her_demos_curriculum_forward_stable_horizon.yaml
