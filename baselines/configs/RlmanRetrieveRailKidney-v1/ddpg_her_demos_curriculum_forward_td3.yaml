description: >-
  The curriculum_forward recipe (ddpg_her_demos_curriculum_forward.yaml) with TD3's critic in
  place of DDPG's: twin critics whose minimum is the target, target policy smoothing and an actor
  updated every second step. Seed 0 of curriculum_forward peaked at 0.65 on its epoch tests at
  152k and 188k steps and then fell to 0.00-0.40 as its one critic's loss rose from about 0.15 to
  0.45-0.57 in the forward stage; this is the one change against that instability
extends: ddpg_her_demos_curriculum_forward.yaml
label: ddpg_her_demos+curriculum_forward_td3
td3: true
