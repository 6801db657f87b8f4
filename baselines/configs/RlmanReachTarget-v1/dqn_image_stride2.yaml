description: >-
  The image DQN row (dqn_image.yaml) in one 60k-step stage with the keypoint encoder's second
  convolution at stride 2 (16 x 16 feature maps): its updates take 2.8-3.7x less time
  (docs/benchmarks.md, `python -m baselines.features`), which puts a run near 1.5 h on two cores,
  inside the image reach's 2 h budget
extends: dqn_image_20k.yaml
label: dqn_image+two_views_aux3_px_stride2
report: true
seeds: [0, 1, 2, 3]
total_steps: 60000
keypoint_stride: 2
