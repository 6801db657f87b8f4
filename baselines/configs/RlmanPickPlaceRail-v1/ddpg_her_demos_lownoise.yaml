description: >-
  DDPG + HER with the 50 shipped demos and a quarter of the episodes started from demo states,
  exploring with Gaussian noise of std 0.1 and no uniform random actions (HER's 0.2 and 30 % leave
  the scripted expert itself 1 success in 10: docs/learning.md)
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+reset25_lownoise
seeds: [0, 1, 2, 3]
noise: 0.1
random_eps: 0.0
