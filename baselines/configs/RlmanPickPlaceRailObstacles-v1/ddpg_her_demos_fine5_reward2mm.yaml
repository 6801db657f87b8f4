description: >-
  The reset25 row (ddpg_her_demos.yaml) with PickPlaceRail's placement recipe
  (ddpg_her_demos_fine_reward2mm_E6.yaml there): the tool-to-site offset features on a 5 mm scale
  (goal_fine_scale 0.005, not 10 mm) and a 2 mm training reward radius inside the 3 mm the tests
  judge. 61 of the reset25 row's 146 misses without a fail held the rail with its site within
  6 mm of the goal, 44 of them 3-6 mm off. At the reset25 row's 60k steps
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+reset25fine5_reward2mm
goal_fine_scale: 0.005
reward_threshold: 0.002
