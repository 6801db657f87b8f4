description: >-
  The PickPlaceRail recipe that meets its 0.95 target (DDPG + HER with the 50 shipped demos, a
  quarter of the episodes started from demo states, Gaussian noise of std 0.1 and no uniform
  random actions, the jaw action as a switch) on the obstacles, with a collision ending a
  training episode as it fails a test one. The 60k row with HER's default noise fails 0.28 of
  its test episodes: its exploration hits the obstacles on the carry
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+reset25_lownoise_binaryjaw
seeds: [0, 1, 2, 3]
total_steps: 120000
noise: 0.1
random_eps: 0.0
binary_jaw: true
fail_ends_episode: true
