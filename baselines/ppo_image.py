"""PPO on the 64 x 64 grey endoscope frame (continuous pd_ee_delta_pos steps), for comparison
with the paper's image DQN.

    python baselines/ppo_image.py --env-id RlmanReachTarget-v1 --seed 0 --total-steps 50000
"""
from __future__ import annotations

import common


def main(argv=None):
    from stable_baselines3 import PPO

    p = common.build_parser("ppo_image", __doc__, total_steps=100_000, num_envs=2, reward_mode="normalized_dense",
                            obs_modes=("image",))
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--n-steps", type=int, default=500)
    p.add_argument("--batch-size", type=int, default=250)
    p.add_argument("--gamma", type=float, default=0.95)
    args = common.finish_args(p.parse_args(argv), "ppo_image")
    run = common.Run(args, "image", off_policy=False)

    def build(venv):
        return PPO("CnnPolicy", venv, learning_rate=args.lr, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=10,
                   gamma=args.gamma, gae_lambda=0.95, clip_range=0.2, tensorboard_log=str(run.out / "tb"), seed=args.seed,
                   device="cpu", verbose=0)

    return common.train(run, build, lambda path, venv: PPO.load(path, env=venv, device="cpu"), normalize=False)


if __name__ == "__main__":
    main()
