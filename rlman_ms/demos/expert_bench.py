"""Success rate of every scripted expert at the hardest settings: E6 (each task's applicable
variables), volume "full", both grasp modes where they apply.

    python -m rlman_ms.demos.expert_bench --episodes 200
"""
from __future__ import annotations

import argparse
import sys

import gymnasium as gym
from tqdm import tqdm

import rlman_ms
from rlman_ms.demos.generate import GRASP_TASKS
from rlman_ms.experts import make_expert
from rlman_ms.utils.files import atomic_write_json


def success_rate(env_id: str, episodes: int, grasp_mode=None, randomization="E6") -> tuple[int, list]:
    kwargs = dict(obs_mode="state", render_backend="none", randomization=randomization, volume="full")
    if grasp_mode:
        kwargs["grasp_mode"] = grasp_mode
    env = gym.make(env_id, **kwargs)
    expert = make_expert(env_id)
    steps = gym.spec(env_id).max_episode_steps
    solved, failed = 0, []
    for seed in tqdm(range(episodes), desc=f"{env_id} {grasp_mode or ''}", leave=False):
        env.reset(seed=seed)
        info = {}
        for _ in range(steps):
            _, _, term, trunc, info = env.step(expert(env))
            if bool(term[0]) or bool(trunc[0]):
                break
        if bool(info["success"][0]):
            solved += 1
        else:
            failed.append(seed)
    env.close()
    return solved, failed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--env-ids", nargs="*", default=list(rlman_ms.ENV_IDS), choices=list(rlman_ms.ENV_IDS), metavar="ENV_ID")
    parser.add_argument("--json", help="write the results here too")
    args = parser.parse_args(argv)
    rows, results = [], {}
    for env_id in args.env_ids:
        for mode in (("attach", "physical") if env_id in GRASP_TASKS else (None,)):
            solved, failed = success_rate(env_id, args.episodes, mode)
            results[f"{env_id}/{mode or '-'}"] = dict(solved=solved, episodes=args.episodes, failed_seeds=failed)
            rows.append(f"| {env_id} | {mode or '-'} | {solved}/{args.episodes} ({100 * solved / args.episodes:.1f} %) |")
            print(rows[-1], flush=True)
    print("| task | grasp mode | expert success, E6, full volume |\n|---|---|---|\n" + "\n".join(rows))
    if args.json:
        atomic_write_json(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
