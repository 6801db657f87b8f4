description: DDPG + HER, sparse reward, goal observations with the fine offset features
algo: ddpg_her
env_id: RlmanReachRail-v1
label: ddpg_her
seeds: [0, 1, 2, 3]
total_steps: 50000
