description: SAC on the state vector, normalised dense reward, at the task's budget
algo: sac
env_id: RlmanPickRail-v1
label: sac
seeds: [0, 1, 2, 3]
total_steps: 40000
reward_mode: normalized_dense
