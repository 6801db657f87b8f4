algo: ddpg_her
env_id: RlmanPickPlaceRail-v1
label: ddpg_her_demos+reset25fine5_reward2mm
description: 'ddpg_her_demos_fine_E5.yaml with a 2 mm training reward radius: the
  reward and HER''s relabelled goals count a placement only within 2 mm, so the policy
  places with a margin inside the 3 mm success radius the tests judge (without it
  most E4 and E6 test misses ended 3.0-4.4 mm from the target)'
seeds:
- 0
- 1
- 2
- 3
total_steps: 40000
num_envs: 1
obs_mode: state
control_mode: null
reward_mode: sparse
randomization: E5
volume: train
eval_volume: test
grasp_mode: null
views: endoscope
demos: /work/main/runs/_demos/RlmanPickPlaceRail-v1/E5-train/trajectory.h5
epoch_episodes: 50
eval_episodes: 10
final_eval_episodes: 50
goal_fine_scale: 0.005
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
config_file: baselines/configs/RlmanPickPlaceRail-v1/ddpg_her_demos_fine_reward2mm_E5.yaml
