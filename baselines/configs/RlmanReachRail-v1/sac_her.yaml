description: SAC with HER on goal observations, sparse reward, at the task's budget
algo: sac
env_id: RlmanReachRail-v1
label: sac_her
seeds: [0, 1, 2, 3]
total_steps: 50000
her: true
reward_mode: sparse
