"""Soak benchmark: a long run of random actions on every task, looking for what a test of a few
hundred steps would not see: NaN or inf anywhere, memory that grows, a rail that leaves the
scene, a tool step far beyond the commanded one, a rail sunk into the table or the kidney.

    python -m rlman_ms.soak                     # 5000 steps per task, both grasp modes
    python -m rlman_ms.soak --steps 1000 --env-ids RlmanPickRail-v1 --json soak.json

Actions are uniform over the action space (control mode: the task's default), episodes reset
when they end. Exit status 1 if a NaN/inf or an escaped rail was seen.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import gymnasium as gym
import numpy as np
import torch
from tqdm import tqdm

import rlman_ms
from rlman_ms.demos.generate import GRASP_TASKS
from rlman_ms.utils.files import atomic_write_json


def _rss_mb() -> float:
    with open(f"/proc/{os.getpid()}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _rail_overlap(u) -> float:
    """Deepest overlap (m) of the rail with a body that is not the tool (CPU sim, one env)."""
    rail = u.rail.actor._bodies[0]
    robot = {b for link in u.agent.robot.links for b in link._bodies}
    depth = 0.0
    for contact in u.scene.px.get_contacts():
        if rail in contact.bodies and not any(b in robot for b in contact.bodies):
            depth = max([depth] + [-p.separation for p in contact.points])
    return depth


def soak(env_id: str, steps: int, grasp_mode=None, seed: int = 0, progress: bool = True) -> dict:
    kwargs = dict(obs_mode="state", render_backend="none")
    if grasp_mode:
        kwargs["grasp_mode"] = grasp_mode
    env = gym.make(env_id, **kwargs)
    u = env.unwrapped
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    has_rail = hasattr(u, "rail")
    non_finite = escapes = episodes = 0
    worst_step, overlaps = 0.0, []
    rss = []
    t0 = time.perf_counter()
    for t in tqdm(range(steps), desc=f"{env_id} {grasp_mode or ''}", leave=False, disable=not progress):
        action = env.action_space.sample()
        before = u.agent.tcp_pos.clone()
        obs, reward, term, trunc, info = env.step(action)
        commanded = max(float(np.linalg.norm(action[:3])), 1.0) * u.step_size
        worst_step = max(worst_step, torch.linalg.norm(u.agent.tcp_pos - before).item() / commanded)
        if not (torch.isfinite(obs).all() and torch.isfinite(reward).all()):
            non_finite += 1
        if has_rail:
            overlaps.append(_rail_overlap(u))
            p = u.rail.pose.p[0]
            if not torch.isfinite(p).all() or p[2] < -0.02 or p[:2].abs().max() > 0.25:
                escapes += 1
        if t % 250 == 0:
            rss.append(_rss_mb())
        if bool(term[0]) or bool(trunc[0]):
            episodes += 1
            obs, _ = env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    overlaps = np.array(overlaps) if overlaps else np.zeros(1)
    half = len(rss) // 2
    return dict(env_id=env_id, grasp_mode=grasp_mode or "-", steps=steps, episodes=episodes, steps_per_s=round(rate, 1),
                non_finite_steps=non_finite, rail_escapes=escapes, worst_tool_step=round(worst_step, 2),
                rail_overlap_mm_p99=round(float(np.percentile(overlaps, 99)) * 1e3, 3),
                rail_overlap_mm_max=round(float(overlaps.max()) * 1e3, 3),
                steps_over_0_5mm=int((overlaps > 5e-4).sum()),
                rss_mb_first_half=round(float(np.mean(rss[:half] or rss)), 1), rss_mb_second_half=round(float(np.mean(rss[half:])), 1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=5000, help="random steps per task and grasp mode")
    parser.add_argument("--env-ids", nargs="*", default=list(rlman_ms.ENV_IDS), choices=list(rlman_ms.ENV_IDS), metavar="ENV_ID")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", help="also write the rows to this JSON file")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error(f"--steps must be at least 1, got {args.steps}")
    torch.set_num_threads(1)
    rows = []
    for env_id in args.env_ids:
        for mode in (("attach", "physical") if env_id in GRASP_TASKS else (None,)):
            rows.append(soak(env_id, args.steps, mode, args.seed, not args.no_progress))
            print(rows[-1], file=sys.stderr, flush=True)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |\n|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join(str(r[k]) for k in keys) + " |")
    if args.json:
        atomic_write_json(args.json, rows)
    return 1 if any(r["non_finite_steps"] or r["rail_escapes"] for r in rows) else 0


if __name__ == "__main__":
    sys.exit(main())
