"""PPO on the 64 x 64 grey endoscope frame (continuous pd_ee_delta_pos steps), for comparison
with the paper's image DQN: ppo.py with --obs-mode image.

    python baselines/ppo_image.py --env-id RlmanReachTarget-v1 --seed 0 --total-steps 50000
"""
from __future__ import annotations

import ppo


def main(argv=None):
    ppo.main(argv, image=True)


if __name__ == "__main__":
    main()
