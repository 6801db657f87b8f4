description: >-
  The generalisation experiment's method at E1: DDPG + HER with demos (generated on the train
  volume) and demo-state resets, goal offset features on a 5 mm scale, trained on the train volume
  and tested on the held-out octant
algo: ddpg_her
env_id: RlmanPickPlaceRail-v1
label: ddpg_her_demos+reset25fine5
seeds: [0, 1, 2, 3]
total_steps: 40000
randomization: E1
volume: train
eval_volume: test
eval_episodes: 10
final_eval_episodes: 50
goal_fine_scale: 0.005
demos: demos/RlmanPickPlaceRail-v1/scripted/trajectory.h5
demo_reset_prob: 0.25
