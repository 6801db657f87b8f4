description: >-
  The curriculum_forward row (ddpg_her_demos_curriculum_forward.yaml) with the two changes that
  steadied the kidney's forward stage (RlmanRetrieveRailKidney-v1's
  ddpg_her_demos_curriculum_forward_stable.yaml: 0.17 IQM at four seeds against the forward row's
  0.03 at one): target networks that follow five times slower (tau 0.01, not HER's 0.05) and half
  of the episodes still starting from a demo once the curriculum reaches the demos' initial
  states (not 0.3). At half the target's 200k steps (about 50 min a run, two side by side)
extends: ddpg_her_demos_curriculum_forward.yaml
label: ddpg_her_demos+curriculum_forward_stable
total_steps: 100000
tau: 0.01
curriculum_final_prob: 0.5
