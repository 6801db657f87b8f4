algo: ddpg_her
env_id: RlmanPickPlaceRail-v1
label: ddpg_her_demos+reset25_lownoise_binaryjaw
description: 'The low-noise DDPG + HER with demos (ddpg_her_demos_lownoise.yaml) with
  the jaw action as a switch: below 0 closes the jaws fully, else opens them. The
  low-noise policies'' failures include stalls at the grasp site with a jaw command
  of about -0.35, which holds the jaws a third open, short of a grasp (results/REPORT.md)'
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
demos: demos/RlmanPickPlaceRail-v1/scripted/trajectory.h5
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
fail_ends_episode: false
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
seed: 0
config_file: baselines/configs/RlmanPickPlaceRail-v1/ddpg_her_demos_lownoise_binaryjaw.yaml
