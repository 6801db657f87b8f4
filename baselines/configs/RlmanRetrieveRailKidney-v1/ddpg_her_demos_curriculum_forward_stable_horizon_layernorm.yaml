description: >-
  The curriculum_forward_stable_horizon row (ddpg_her_demos_curriculum_forward_stable_horizon.yaml)
  with a LayerNorm after each hidden layer of the critic, the one change. Every kidney row from
  demos so far swings between epoch tests: the horizon row's seeds went from 0.40-0.60 to 0.00-0.05
  and back within 20k steps, in many 0.00s with the rail left where it starts in every episode
  (the mean final distance its initial 0.115 m), so where a run stops decides its figure more
  than how far it has learned. A policy that forgets the approach it had is one that chases a
  critic overrating actions away from the data; with layer-normalised features a critic cannot
  extrapolate to such values (RLPD, Ball et al. 2023)
extends: ddpg_her_demos_curriculum_forward_stable_horizon.yaml
label: ddpg_her_demos+curriculum_forward_stable_horizon_layernorm
critic_layer_norm: true
