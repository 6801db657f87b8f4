"""How much exploration noise a task tolerates: the scripted expert run with DDPG+HER's
exploration (Gaussian noise of std `noise` on every action dimension, clipped to the action box,
and with probability `random_eps` a uniform random action instead), and its success counted.
Where even the noisy expert fails, the noisy learner cannot succeed from demo states either.

    python -m baselines.exploration --env-id RlmanPickPlaceRailObstacles-v1 --episodes 10
    python -m baselines.exploration --env-id RlmanPickRail-v1 --settings 0.3,0.2 0,0.1
    python -m baselines.exploration --env-id RlmanPickPlaceRailObstacles-v1 --settings 0,0.2 --noise-on arm

Each setting is `random_eps,noise`; --noise-on arm / jaw puts the Gaussian noise on the arm's
dimensions or on the jaw's (the last) only. The expert acts in the task's default control mode,
the one the baselines train in (pd_ee_delta_pose for the kidney, pd_ee_delta_pos for the others).
"""
from __future__ import annotations

import argparse
import sys

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import rlman_ms
from rlman_ms.experts import make_expert

DEFAULT_SETTINGS = ((0.3, 0.2), (0.0, 0.2), (0.1, 0.1), (0.0, 0.1))
"""(random_eps, noise): HER's defaults first, then less of each."""
NOISE_ON = ("all", "arm", "jaw")


def noisy_expert_success(env_id: str, random_eps: float, noise: float, episodes: int, seed: int = 0,
                         noise_on: str = "all", progress: bool = True) -> dict:
    """{"success_once", "success_at_end", "fail"}: shares of `episodes` seeded episodes (seed,
    seed + 1, ...) of the scripted expert with the exploration noise (Gaussian on the action
    dimensions that noise_on names: all, the arm's or the jaw's)."""
    if not 0.0 <= random_eps <= 1.0 or noise < 0:
        raise ValueError(f"random_eps must lie in [0, 1] and noise be >= 0, got {random_eps}, {noise}")
    if noise_on not in NOISE_ON:
        raise ValueError(f"noise_on must be one of {NOISE_ON}, got {noise_on!r}")
    env = gym.make(env_id, obs_mode="state", render_backend="none")
    expert = make_expert(env_id)
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    width = env.unwrapped.single_action_space.shape[0]
    mask = torch.ones(width)  # the jaw's command is the action's last dimension
    if noise_on == "arm":
        mask[-1] = 0.0
    elif noise_on == "jaw":
        mask[:-1] = 0.0
    once = end = failed = 0
    for k in tqdm(range(episodes), desc=f"{env_id} eps {random_eps} std {noise}", disable=not progress):
        env.reset(seed=seed + k)
        reached = fail = False
        for _ in range(gym.spec(env_id).max_episode_steps):
            action = expert(env.unwrapped)
            action = (action + noise * mask * torch.randn(action.shape, generator=gen)).clamp(-1, 1)
            if rng.random() < random_eps:
                action = torch.rand(action.shape, generator=gen) * 2 - 1
            _, _, _, _, info = env.step(action)
            reached |= bool(info["success"])
            if bool(info["fail"]):  # a collision or the rail off the table: the test episode is lost
                fail = True
                break
        once, end, failed = once + reached, end + (bool(info["success"]) and not fail), failed + fail
    env.close()
    return dict(success_once=once / episodes, success_at_end=end / episodes, fail=failed / episodes)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.exploration", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env-id", nargs="+", required=True, choices=list(rlman_ms.ENV_IDS), metavar="ENV_ID")
    p.add_argument("--settings", nargs="+", default=[f"{e},{n}" for e, n in DEFAULT_SETTINGS], metavar="EPS,STD")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise-on", default="all", choices=NOISE_ON, help="the action dimensions of the Gaussian noise")
    args = p.parse_args(argv)
    settings = []
    for item in args.settings:
        try:
            eps, std = (float(x) for x in item.split(","))
        except ValueError:
            p.error(f"--settings takes random_eps,noise pairs such as 0.3,0.2; got {item!r}")
        settings.append((eps, std))
    if args.episodes < 1:
        p.error("--episodes must be at least 1")
    print("| task | random_eps | noise std | noise on | success once | success at end | fail |")
    print("|---|---|---|---|---|---|---|")
    for env_id in args.env_id:
        for eps, std in settings:
            r = noisy_expert_success(env_id, eps, std, args.episodes, args.seed, args.noise_on)
            print(f"| {env_id} | {eps} | {std} | {args.noise_on} | {r['success_once']:.2f} | {r['success_at_end']:.2f} | {r['fail']:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
