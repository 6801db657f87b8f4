algo: dqn_image
env_id: RlmanReachTarget-v1
label: dqn_image+two_views_aux3_px_stride2
description: 'The image DQN row (dqn_image.yaml) in one 60k-step stage with the keypoint
  encoder''s second convolution at stride 2 (16 x 16 feature maps): its updates take
  2.8-3.7x less time (docs/benchmarks.md, `python -m baselines.features`), which puts
  a run near 1.5 h on two cores, inside the image reach''s 2 h budget'
seeds:
- 0
- 1
- 2
- 3
total_steps: 60000
num_envs: 1
obs_mode: image
control_mode: null
reward_mode: dense
randomization: null
volume: full
eval_volume: full
grasp_mode: null
views: two_views
demos: null
epoch_episodes: 50
eval_episodes: 20
final_eval_episodes: 100
goal_fine_scale: 0.01
continue_from_label: null
report: true
lr: 0.001
buffer_size: 20000
batch_size: 64
gamma: 0.9
learning_starts: 1000
exploration_fraction: 0.2
step_fraction: 0.5
reward_shaping: progress
gradient_steps: 1
target_update_interval: 500
net_arch:
- 256
- 256
cnn: keypoints
keypoint_stride: 2
expert_episodes: 0
demo_batch_size: 64
margin: 0.8
margin_weight: 1.0
demo_pretrain_steps: 0
aux_weight: 10.0
aux_parts:
- offset
- tool
- goal
- pixels
aux_pixel_weight: 1.0
aux_pretrain_frames: 5000
aux_pretrain_steps: 1500
aux_pretrain_loss: 0.0
aux_pretrain_expert: 0.8
threads: 1
seed: 2
config_file: baselines/configs/RlmanReachTarget-v1/dqn_image_stride2.yaml
