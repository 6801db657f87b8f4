"""The paper's image-based reach: DQN on the 64 x 64 grey endoscope frame of
RlmanReachTarget-v1, with discrete tool steps along +-x, +-y, +-z and stay (half steps, 2.5 mm, by default: see
rlman_ms.learning.DiscreteStepActions).

    python baselines/dqn_image.py --env-id RlmanReachTarget-v1 --seed 0 --total-steps 50000
"""
from __future__ import annotations

import common


def main(argv=None):
    from stable_baselines3 import DQN

    from rlman_ms.learning import DiscreteStepActions

    p = common.build_parser("dqn_image", __doc__, total_steps=50_000, num_envs=1, reward_mode="dense", obs_modes=("image",))
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--buffer-size", type=int, default=20_000, help="frames kept (2 x 4 kB each)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--exploration-fraction", type=float, default=0.3)
    p.add_argument("--step-fraction", type=float, default=0.5, help="discrete step length / sigma (1 = 5 mm)")
    args = common.finish_args(p.parse_args(argv), "dqn_image")
    if args.num_envs != 1:
        raise SystemExit("dqn_image.py trains one env in-process (--num-envs 1)")
    run = common.Run(args, "image", off_policy=True, wrap_env=lambda env: DiscreteStepActions(env, args.step_fraction))

    def build(venv):
        return DQN("CnnPolicy", venv, learning_rate=args.lr, buffer_size=args.buffer_size, batch_size=args.batch_size,
                   learning_starts=args.learning_starts, gamma=args.gamma, train_freq=4, gradient_steps=1,
                   target_update_interval=1000, exploration_fraction=args.exploration_fraction, exploration_final_eps=0.05,
                   tensorboard_log=str(run.out / "tb"), seed=args.seed, device="cpu", verbose=0)

    return common.train(run, build, lambda path, venv: DQN.load(path, env=venv, device="cpu"), normalize=False)


if __name__ == "__main__":
    main()
