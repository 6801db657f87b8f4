description: >-
  The curriculum_forward row (ddpg_her_demos_curriculum_forward.yaml) against its late collapse.
  Its seed 0 reached 0.65 on the epoch tests at 152k and 188k steps, in the forward stage, and then
  fell to 0.00-0.40 while the critic's loss rose from about 0.15 to 0.45-0.57 and the training
  episodes' success fell from 0.29 to 0.03-0.05. Two changes against that: target networks that
  follow five times slower (tau 0.01, not HER's 0.05), and half of the episodes still start from
  a demo in the forward stage (not 0.3), so the step from the curriculum's 0.8 is smaller and the
  replay keeps filling with transitions that reach the goal
extends: ddpg_her_demos_curriculum_forward.yaml
label: ddpg_her_demos+curriculum_forward_stable
tau: 0.01
curriculum_final_prob: 0.5
