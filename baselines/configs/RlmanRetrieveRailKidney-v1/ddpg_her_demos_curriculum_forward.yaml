description: >-
  The reverse curriculum (ddpg_her_demos_curriculum.yaml) judged as the tests judge, with a
  forward stage and the jaw action as a switch. Its seed-0 policy met the goal at some step of
  0.55 of the test episodes but held it to the end in 0.15 (20 test episodes at 166k steps):
  6 of 20 ended on the site with the base normal 11-42 deg off, 3 lost the rail after placing
  it, 2 stopped at the grasp site without grasping and 6 never went to the rail. Here a
  curriculum episode counts only if the goal is still met at its last step, the starts move
  back 10 steps at a time, once they are the demos' initial states only 0.3 of the episodes
  start from a demo (RFCL's forward stage: the task's own initial states), and below 0 the jaw
  action closes the jaws fully (binary_jaw; the same stall at the site is in the PickPlaceRail
  failures, results/REPORT.md)
extends: ddpg_her_demos_curriculum.yaml
label: ddpg_her_demos+curriculum_forward
curriculum_judge: end
curriculum_step: 10
curriculum_final_prob: 0.3
binary_jaw: true
