# What the benchmark asks of learned policies, judged by `python -m baselines.report` in the
# "Targets" table of results/REPORT.md (baselines/targets.py says how). A target picks the reported
# rows it judges by task, algorithm, demos, observations, preset and volumes; of those with at least
# min_seeds seeds, within the budget in env steps and in wall minutes per run (2 cores, two runs
# sharing), the best must reach an IQM of test success of at least `success`, a fail rate of at most
# max_fail and a train - test gap of at most max_gap. A target with no `success` asks for a row
# trained for the whole budget, whatever it reaches (the PPO and SAC baselines).
min_seeds: 4
targets:
  # the two hardest tasks, from the 50 shipped demos
  - {task: RlmanRetrieveRailKidney-v1, method: RL from the 50 shipped demos, algo: [ddpg_her, sac], demos: true,
     success: 0.80, max_steps: 300000, max_wall_min: 180}
  - {task: RlmanPickPlaceRailObstacles-v1, method: RL from the 50 shipped demos, algo: [ddpg_her, sac], demos: true,
     success: 0.90, max_fail: 0.05, max_steps: 200000, max_wall_min: 120}
  # pick-and-place at the default randomisation, and the paper's E1-E6 on the train -> test split
  - {task: RlmanPickPlaceRail-v1, method: RL from demos, algo: [ddpg_her, sac], demos: true,
     success: 0.95, max_steps: 60000}
  - {task: RlmanPickPlaceRail-v1, method: RL from demos, algo: [ddpg_her, sac], demos: true,
     presets: [E1, E2, E3, E4, E5, E6], volume: train, eval_volume: test,
     success: 0.90, max_gap: 0.05, max_steps: 60000}
  # the solved tasks hold at four seeds, at their budgets
  - {task: RlmanPickRail-v1, method: RL from demos, algo: [ddpg_her, sac], demos: true, success: 0.95, max_steps: 40000}
  - {task: RlmanReachRail-v1, method: off-policy RL with HER, algo: [ddpg_her, sac], success: 0.95, max_steps: 50000}
  - {task: RlmanReachTarget-v1, method: off-policy RL with HER (state), algo: [ddpg_her, sac], success: 0.95,
     max_steps: 30000}
  - {task: RlmanReachTarget-v1, method: image RL, obs_mode: image, success: 0.95, max_steps: 60000, max_wall_min: 120}
  # the promised baselines, one row each at the task's budget
  - {task: RlmanRetrieveRailKidney-v1, method: PPO, algo: [ppo], max_steps: 300000, max_wall_min: 180}
  - {task: RlmanRetrieveRailKidney-v1, method: SAC, algo: [sac], demos: false, max_steps: 300000, max_wall_min: 180}
  - {task: RlmanPickPlaceRailObstacles-v1, method: PPO, algo: [ppo], max_steps: 200000, max_wall_min: 120}
  - {task: RlmanPickPlaceRailObstacles-v1, method: SAC, algo: [sac], demos: false, max_steps: 200000, max_wall_min: 120}
  - {task: RlmanPickPlaceRail-v1, method: PPO, algo: [ppo], max_steps: 60000}
  - {task: RlmanPickPlaceRail-v1, method: SAC, algo: [sac], demos: false, max_steps: 60000}
  - {task: RlmanPickRail-v1, method: PPO, algo: [ppo], max_steps: 40000}
  - {task: RlmanPickRail-v1, method: SAC, algo: [sac], demos: false, max_steps: 40000}
  - {task: RlmanReachRail-v1, method: PPO, algo: [ppo], max_steps: 50000}
  - {task: RlmanReachRail-v1, method: SAC, algo: [sac], demos: false, max_steps: 50000}
  - {task: RlmanReachTarget-v1, method: PPO, algo: [ppo], obs_mode: state, max_steps: 30000}
  - {task: RlmanReachTarget-v1, method: SAC, algo: [sac], obs_mode: state, demos: false, max_steps: 30000}
