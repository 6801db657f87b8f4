"""PPO (Stable-Baselines3) on an rlman_ms task, subprocess envs: state observations (MLP), or
with --obs-mode image the 64 x 64 grey endoscope frame (CNN; baselines/ppo_image.py).

    python baselines/ppo.py --env-id RlmanReachRail-v1 --seed 0 --total-steps 50000
"""
from __future__ import annotations

import common


def main(argv=None, image: bool = False):
    from stable_baselines3 import PPO

    p = common.build_parser("ppo_image" if image else "ppo", __doc__, total_steps=100_000, num_envs=2,
                            reward_mode="normalized_dense", obs_modes=("image",) if image else ("state", "image"))
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--n-steps", type=int, default=500, help="rollout steps per env and update")
    p.add_argument("--batch-size", type=int, default=250)
    p.add_argument("--gamma", type=float, default=0.95)
    args = p.parse_args(argv)
    image = args.obs_mode == "image"
    args = common.finish_args(args, "ppo_image" if image else "ppo")
    run = common.Run(args, "image" if image else "state", off_policy=False)

    def build(venv):
        policy = dict(policy="CnnPolicy", policy_kwargs=common.image_policy_kwargs(args)) if image else dict(policy="MlpPolicy", policy_kwargs=dict(net_arch=[256, 256]))
        return PPO(env=venv, learning_rate=args.lr, n_steps=args.n_steps, batch_size=args.batch_size, n_epochs=10,
                   gamma=args.gamma, gae_lambda=0.95, clip_range=0.2, ent_coef=0.0, tensorboard_log=str(run.out / "tb"),
                   seed=args.seed, device="cpu", verbose=0, **policy)

    # images are not run through the observation normaliser
    return common.train(run, build, lambda path, venv: PPO.load(path, env=venv, device="cpu"), normalize=not image)


if __name__ == "__main__":
    main()
