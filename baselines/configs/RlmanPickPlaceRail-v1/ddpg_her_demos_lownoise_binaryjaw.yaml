description: >-
  The low-noise DDPG + HER with demos (ddpg_her_demos_lownoise.yaml) with the jaw action as a
  switch: below 0 closes the jaws fully, else opens them. The low-noise policies' failures
  include stalls at the grasp site with a jaw command of about -0.35, which holds the jaws a
  third open, short of a grasp (results/REPORT.md)
extends: ddpg_her_demos_lownoise.yaml
label: ddpg_her_demos+reset25_lownoise_binaryjaw
binary_jaw: true
