description: SAC on the state vector, normalised dense reward, at the task's budget
algo: sac
env_id: RlmanRetrieveRailKidney-v1
label: sac
seeds: [0, 1, 2, 3]
total_steps: 300000
reward_mode: normalized_dense
