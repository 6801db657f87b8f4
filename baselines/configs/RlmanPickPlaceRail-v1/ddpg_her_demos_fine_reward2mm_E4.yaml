description: >-
  ddpg_her_demos_fine_E4.yaml with a 2 mm training reward radius: the reward and HER's relabelled
  goals count a placement only within 2 mm, so the policy places with a margin inside the 3 mm
  success radius the tests judge (without it most E4 and E6 test misses ended 3.0-4.4 mm from
  the target)
extends: ddpg_her_demos_fine_E4.yaml
label: ddpg_her_demos+reset25fine5_reward2mm
reward_threshold: 0.002
