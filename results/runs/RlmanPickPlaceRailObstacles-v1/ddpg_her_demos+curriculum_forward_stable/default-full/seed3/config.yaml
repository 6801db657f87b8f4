algo: ddpg_her
env_id: RlmanPickPlaceRailObstacles-v1
label: ddpg_her_demos+curriculum_forward_stable
description: 'The curriculum_forward row (ddpg_her_demos_curriculum_forward.yaml)
  with the two changes that steadied the kidney''s forward stage (RlmanRetrieveRailKidney-v1''s
  ddpg_her_demos_curriculum_forward_stable.yaml: 0.17 IQM at four seeds against the
  forward row''s 0.03 at one): target networks that follow five times slower (tau
  0.01, not HER''s 0.05) and half of the episodes still starting from a demo once
  the curriculum reaches the demos'' initial states (not 0.3). Half the 200k budget,
  so that four seeds run in one sitting on two cores: the obstacle demos are short
  (31-66 steps), so the curriculum has fewer starts to move through than the kidney''s'
seeds:
- 0
- 1
- 2
- 3
total_steps: 100000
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
epoch_episodes: 100
eval_episodes: 20
final_eval_episodes: 100
goal_fine_scale: 0.01
continue_from_label: null
report: true
td3: false
critic_layer_norm: false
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
curriculum_step: 5
curriculum_window: 20
curriculum_threshold: 0.5
curriculum_hold: 30
curriculum_judge: end
curriculum_final_prob: 0.5
fail_ends_episode: true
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
config_file: baselines/configs/RlmanPickPlaceRailObstacles-v1/ddpg_her_demos_curriculum_forward_stable.yaml
