description: >-
  The reverse curriculum (ddpg_her_demos_curriculum.yaml) judged as the tests judge, with a
  forward stage and the jaw action as a switch. Its seed-0 policy at 64k steps held the rail at
  the end of none of 19 failed test episodes of 20: the tool ended 4 mm to 23 cm from the grasp
  site with the jaws 0.17-0.85 open, and 2 episodes hit an obstacle. Here a curriculum episode
  counts only if the goal is still met at its last step, once the starts are the demos' initial
  states only 0.3 of the episodes start from a demo (RFCL's forward stage), and below 0 the jaw
  action closes the jaws fully (binary_jaw)
extends: ddpg_her_demos_curriculum.yaml
label: ddpg_her_demos+curriculum_forward
curriculum_judge: end
curriculum_final_prob: 0.3
binary_jaw: true
