description: >-
  The fine5_reward2mm row acting through the obstacle safety layer (obstacle_shield 0.002): every
  action of every env, training and test alike, has its tool motion changed as little as it can be
  so that the tool and a rail it holds or pushes keep 2 mm from the obstacles (the task's
  shield_action). The policy learns in the shielded task and is tested in it; the safety layer
  reads only what the state holds (the tool, the rail's pose and the obstacles' boxes).
extends: ddpg_her_demos_fine5_reward2mm.yaml
label: ddpg_her_demos+reset25fine5_reward2mm_shield
obstacle_shield: 0.002
