algo: ddpg_her
env_id: RlmanRetrieveRailKidney-v1
label: ddpg_her_demos+curriculum_forward_stable
description: 'The curriculum_forward row (ddpg_her_demos_curriculum_forward.yaml)
  against its late collapse. Its seed 0 reached 0.65 on the epoch tests at 152k and
  188k steps, in the forward stage, and then fell to 0.00-0.40 while the critic''s
  loss rose from about 0.15 to 0.45-0.57 and the training episodes'' success fell
  from 0.29 to 0.03-0.05. Two changes against that: target networks that follow five
  times slower (tau 0.01, not HER''s 0.05), and half of the episodes still start from
  a demo in the forward stage (not 0.3), so the step from the curriculum''s 0.8 is
  smaller and the replay keeps filling with transitions that reach the goal'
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
seed: 3
config_file: baselines/configs/RlmanRetrieveRailKidney-v1/ddpg_her_demos_curriculum_forward_stable.yaml
