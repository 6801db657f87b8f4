description: >-
  ddpg_her_demos_fine_reward2mm_E4.yaml with the target's whole 60k budget. At 40k its IQM met
  the target (0.94) but the train - test gap, 0.09, did not: the two weaker seeds' epoch tests
  were still rising (0.8 at 35k, 0.9-1.0 at 40k), and every test failure held the rail by the
  post next to the site, a choice the held-out octant's goals still move
extends: ddpg_her_demos_fine_reward2mm_E4.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_60k
total_steps: 60000
