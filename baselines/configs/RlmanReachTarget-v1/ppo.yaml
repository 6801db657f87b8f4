description: PPO on the state vector, normalised dense reward, 2 subprocess envs, at the task's budget
algo: ppo
env_id: RlmanReachTarget-v1
label: ppo
seeds: [0, 1, 2, 3]
total_steps: 30000
num_envs: 2
reward_mode: normalized_dense
