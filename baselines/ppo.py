"""PPO (Stable-Baselines3) on an rlman_ms task, state observations, subprocess envs.

    python baselines/ppo.py --env-id RlmanReachRail-v1 --seed 0 --total-steps 50000
"""
from __future__ import annotations

import common


def main(argv=None):
    from stable_baselines3 import PPO

    p = common.build_parser("ppo", __doc__, total_steps=100_000, num_envs=2, reward_mode="normalized_dense")
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--n-steps", type=int, default=500, help="rollout steps per env and update")
    p.add_argument("--batch-size", type=int, default=250)
    p.add_argument("--gamma", type=float, default=0.95)
    args = common.finish_args(p.parse_args(argv), "ppo")
    run = common.Run(args, "state", off_policy=False)

    def build(venv):
        return PPO("MlpPolicy", venv, learning_rate=args.lr, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=10,
                   gamma=args.gamma, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, policy_kwargs=dict(net_arch=[256, 256]),
                   tensorboard_log=str(run.out / "tb"), seed=args.seed, device="cpu", verbose=0)

    return common.train(run, build, lambda path, venv: PPO.load(path, env=venv, device="cpu"))


if __name__ == "__main__":
    main()
