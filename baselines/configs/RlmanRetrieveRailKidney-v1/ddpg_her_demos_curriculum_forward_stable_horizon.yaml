description: >-
  The curriculum_forward_stable row (ddpg_her_demos_curriculum_forward_stable.yaml) with demos
  that hold the goal to the step limit. Its misses include policies that seat the rail and then
  let it slide off the curved surface (19 and 39 of 100 test episodes at seeds 0 and 1), and the
  shipped demos end 3 steps after the goal is first met (steps 53-68 of 200): they show the seat,
  not the hold that a test judges at its last step. The expert, stepped on to the 200 steps,
  holds the goal to the end, so these 50 demos (rlman_ms.demos.generate --hold-to-horizon, seeds
  from 0) put holding transitions into the demo buffer and curriculum starts with the rail seated
  and held; the one change
extends: ddpg_her_demos_curriculum_forward_stable.yaml
label: ddpg_her_demos+curriculum_forward_stable_horizon
demos: demos/RlmanRetrieveRailKidney-v1/scripted_horizon/trajectory.h5
