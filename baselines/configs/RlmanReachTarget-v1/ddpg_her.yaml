description: DDPG + HER from the state vector, without the fine offset features
algo: ddpg_her
env_id: RlmanReachTarget-v1
label: ddpg_her+coarse
seeds: [0, 1, 2, 3]
total_steps: 30000
goal_fine_scale: 0
