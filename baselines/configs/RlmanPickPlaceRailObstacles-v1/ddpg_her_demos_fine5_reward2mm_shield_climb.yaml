description: >-
  The shield row with the safety layer's climb (obstacle_shield_climb): the horizontal tool motion
  the layer takes away to keep 2 mm from an obstacle comes back as a rise, so a push against an
  obstacle's side lifts the tool and a held rail over it instead of holding them there. Everything
  else is the shield row's: the policy learns and is tested through the same layer.
extends: ddpg_her_demos_fine5_reward2mm_shield.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield_climb
obstacle_shield_climb: true
