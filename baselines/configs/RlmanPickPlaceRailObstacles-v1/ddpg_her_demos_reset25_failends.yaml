description: >-
  The reset25 row (ddpg_her_demos.yaml) with one change: a collision (any fail) ends a training
  episode as an absorbing failure, as it ends the episode's success in a test. The reset25 row
  runs its training episodes on past a collision, so its sparse reward never sees one, and 0.29-0.39
  of its test episodes fail, most of them while it carries the rail. At 100k steps, half the
  target's budget (about 40 min a run, two side by side); its epoch tests at 60k compare with the
  reset25 row's last ones
extends: ddpg_her_demos.yaml
label: ddpg_her_demos+reset25_failends
total_steps: 100000
fail_ends_episode: true
