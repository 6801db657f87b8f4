algo: ddpg_her
env_id: RlmanPickPlaceRail-v1
label: ddpg_her_demos+reset25fine5_reward2mm_60k
description: 'ddpg_her_demos_fine_reward2mm_E4.yaml with the target''s whole 60k budget.
  At 40k its IQM met the target (0.94) but the train - test gap, 0.09, did not: the
  two weaker seeds'' epoch tests were still rising (0.8-0.9 at 35k, 0.9-1.0 at 40k),
  and every test failure held the rail by the post next to the site, a choice the
  held-out octant''s goals still move'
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
randomization: E4
volume: train
eval_volume: test
grasp_mode: null
views: endoscope
demos: /work/main/runs/_demos/RlmanPickPlaceRail-v1/E4-train/trajectory.h5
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
seed: 2
config_file: baselines/configs/RlmanPickPlaceRail-v1/ddpg_her_demos_fine_reward2mm_E4_60k.yaml
