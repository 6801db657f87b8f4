"""SAC (Stable-Baselines3) on an rlman_ms task: state observations and a dense reward by
default; with --her, goal observations, HER relabelling and the sparse reward.

    python baselines/sac.py --env-id RlmanReachRail-v1 --seed 0 --total-steps 50000
"""
from __future__ import annotations

import common


def main(argv=None):
    from stable_baselines3 import SAC, HerReplayBuffer

    p = common.build_parser("sac", __doc__, total_steps=100_000, num_envs=1, reward_mode="normalized_dense")
    p.add_argument("--her", action="store_true", help="goal observations + HER (use with --reward-mode sparse)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--train-freq", type=int, default=10, help="env steps between updates")
    p.add_argument("--gradient-steps", type=int, default=4, help="updates each time (0.4 per env step, as ddpg_her.py)")
    args = p.parse_args(argv)
    args = common.finish_args(args, "sac_her" if args.her else "sac")
    run = common.Run(args, "goal" if args.her else "state", off_policy=True)

    def build(venv):
        her = dict(replay_buffer_class=HerReplayBuffer,
                   replay_buffer_kwargs=dict(n_sampled_goal=4, goal_selection_strategy="future")) if args.her else {}
        return SAC("MultiInputPolicy" if args.her else "MlpPolicy", venv, learning_rate=args.lr, batch_size=args.batch_size,
                   buffer_size=args.total_steps, learning_starts=args.learning_starts, gamma=args.gamma, tau=0.05,
                   train_freq=args.train_freq, gradient_steps=args.gradient_steps,
                   policy_kwargs=run.goal_policy_kwargs(net_arch=[256, 256, 256]) if args.her else dict(net_arch=[256, 256, 256]),
                   tensorboard_log=str(run.out / "tb"), seed=args.seed,
                   device="cpu", verbose=0, **her)

    return common.train(run, build, lambda path, venv: SAC.load(path, env=venv, device="cpu"))


if __name__ == "__main__":
    main()
