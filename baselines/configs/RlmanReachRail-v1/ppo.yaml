description: PPO on the state vector, normalised dense reward, 2 subprocess envs, at the task's budget (DDPG+HER's 50k steps)
algo: ppo
env_id: RlmanReachRail-v1
label: ppo
seeds: [0, 1, 2, 3]
total_steps: 50000
num_envs: 2
reward_mode: normalized_dense
