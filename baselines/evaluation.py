"""Test episodes and the statistics the report gives: success at the episode's end, the
interquartile mean over seeds and its bootstrap interval (as rliable computes them)."""
from __future__ import annotations

from typing import Callable

import numpy as np

EVAL_SEED_BASE = 1_000_000
"""Test episodes use seeds EVAL_SEED_BASE + i (epoch tests) and 2 EVAL_SEED_BASE + i (the final
test), disjoint from training's."""


def _goal_points(env):
    u = env.unwrapped
    return u.achieved_goal()[0].cpu().numpy(), u.desired_goal()[0].cpu().numpy()


def _scalars(info: dict) -> dict:
    """The task's scalar info values (distances, flags such as is_grasped), as plain numbers."""
    out = {}
    for key, value in info.items():
        if key in ("success", "is_success", "fail", "elapsed_steps") or np.ndim(value) != 0:
            continue
        if isinstance(value, (bool, int, float, np.bool_, np.number)):
            out[key] = bool(value) if isinstance(value, (bool, np.bool_)) else round(float(value), 6)
    return out


def evaluate(predict: Callable, make: Callable, episodes: int, seed_base: int = EVAL_SEED_BASE) -> list[dict]:
    """Run `episodes` test episodes (seeds seed_base + i) with predict(obs) -> action; make()
    builds the env. An episode runs to the step limit (success must hold at the end) unless it
    fails first: a fail (a collision, the rail off the table) ends it, unsuccessful, as the
    tasks' termination defines it. One dict per episode, with the task's scalar info values at
    its last step as end_<key> (how a failed episode ended: is_grasped, tool_to_site_dist...)."""
    env = make()
    rows = []
    try:
        for i in range(episodes):
            obs, info = env.reset(seed=seed_base + i)
            a0, d0 = _goal_points(env)
            ret, success_once, fail_once, steps = 0.0, False, False, 0
            while True:
                obs, reward, term, trunc, info = env.step(predict(obs))
                ret += reward
                steps += 1
                success_once |= bool(info["success"])
                failed = bool(info.get("fail", False))
                fail_once |= failed
                if term or trunc or failed:
                    break
            a1, d1 = _goal_points(env)
            rows.append(dict(seed=seed_base + i, success_at_end=bool(info["success"]) and not fail_once, success_once=success_once,
                             fail_once=fail_once, fail_at_end=bool(info.get("fail", False)), ret=ret, steps=steps,
                             initial_distance=float(np.linalg.norm(d0 - a0)), final_distance=float(np.linalg.norm(d1 - a1)),
                             **{f"end_{k}": v for k, v in _scalars(info).items()}))
    finally:
        env.close()
    return rows


def evaluate_from_demo_states(predict: Callable, env, demos, backs, episodes: int, hold: int,
                              seed_base: int = EVAL_SEED_BASE) -> list[dict]:
    """Test episodes that start from demo states: for each b in backs, `episodes` episodes (seeds
    seed_base + i pick the demo) from the state b steps before a demo's end (its initial state
    once b reaches its length), each lasting b + hold steps (at most the task's limit) and judged
    at its last step, as the tests and the curriculum's gate with judge="end" judge. Where the
    success falls as b grows says which part of the task a policy has not learnt (the approach,
    the grasp, the carry). env: a goal or state env of the run's settings (Run.make_one). One dict
    per episode: back, demo, start_step, success_at_end, fail_once, steps."""
    from rlman_ms.learning import ReverseCurriculumResets

    starts = ReverseCurriculumResets(env, demos, 1.0, step=1, window=10 ** 9, threshold=1.0, hold=hold, judge="end")
    rows = []
    for back in backs:
        if int(back) != back or back < 1:
            raise ValueError(f"demo-state starts: back must be a whole number of steps >= 1, got {back}")
        starts.back = int(back)
        for i in range(episodes):
            obs, info = starts.reset(seed=seed_base + i)
            demo, start_step = starts.start
            fail_once, steps = False, 0
            while True:
                obs, _, term, trunc, info = starts.step(predict(obs))
                steps += 1
                fail_once |= bool(info.get("fail", False))
                if term or trunc or fail_once:
                    break
            rows.append(dict(back=int(back), demo=demo, start_step=start_step,
                             success_at_end=bool(info["success"]) and not fail_once, fail_once=fail_once, steps=steps))
    return rows


def summarise(rows: list[dict]) -> dict:
    m = lambda k: float(np.mean([r[k] for r in rows]))
    return dict(success_at_end=m("success_at_end"), success_once=m("success_once"), fail_once=m("fail_once"),
                fail_at_end=m("fail_at_end"), **{"return": m("ret")}, final_distance=m("final_distance"),
                eval_episodes=len(rows))


def iqm(x) -> float:
    """Interquartile mean: the mean of the middle 50 % (scipy's trim_mean(x, 0.25), as rliable)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(x, dtype=float), 0.25))


def bootstrap_ci(x, stat=iqm, reps: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of stat over runs (resampled with replacement)."""
    x = np.asarray(x, dtype=float)
    rng = np.random.default_rng(seed)
    samples = [stat(x[rng.integers(0, len(x), len(x))]) for _ in range(reps)]
    lo, hi = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def iqm_text(iqm_value: float, ci) -> str:
    """An IQM with its bootstrap interval as the report prints it (no interval below 3 seeds)."""
    return f"{iqm_value:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else f"{iqm_value:.2f} (< 3 seeds)"
