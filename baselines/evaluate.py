"""Evaluate a trained run (its final model, or its latest checkpoint) on any task settings,
with a video of the first few episodes.

    python -m baselines.evaluate runs/RlmanReachRail-v1/ddpg_her/default-full/seed0 --episodes 50 --video 3
    python -m baselines.evaluate RUN --randomization E6 --volume test
    python -m baselines.evaluate RUN --episodes 100 --video 0 --failure-videos 5
    python -m baselines.evaluate RUN --episodes 100 --video 0 --seed 2000000 --obstacle-shield 0.002
    python -m baselines.evaluate RUN --episodes 100 --video 0 --obstacle-shield 0.002 --obstacle-shield-climb
    python -m baselines.evaluate RUN --episodes 0 --video 0 --demo-starts 10,20,40,70 --demo-episodes 20
    python -m baselines.evaluate RUN --episodes 100 --video 0 --seed 2000000 --online-actor

Writes <out>/eval.json (summary), <out>/episodes.csv and <out>/video_<seed>.mp4; with
--failure-videos, also the first failed episodes' videos and, beside each, <out>/strip_<seed>.png:
STRIP_FRAMES frames spread over the episode in one image, to see at a glance how it fails.
With --demo-starts, also <out>/demo_starts.csv and eval.json's demo_starts: the policy's success
from demo states that many steps before the demos' ends (evaluation.evaluate_from_demo_states),
which says where along the task a policy that fails from the task's starts stops being able to
finish it.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space, is_image_space_channels_first
from stable_baselines3.common.vec_env import VecTransposeImage

from baselines.config import repo_path
from baselines.evaluation import EVAL_SEED_BASE, evaluate, evaluate_from_demo_states, summarise
from baselines.run import Run, RunError, load_run
from baselines.wrappers import BinaryJawActions
from rlman_ms.randomization import from_text
from rlman_ms.utils.files import atomic_write_csv, atomic_write_json
from rlman_ms.utils.render import renderer_held

STRIP_FRAMES = 6
STRIP_HEIGHT = 256  # px of each strip frame (the render is scaled down to it)


def record_video(predict, run, path: Path, seed: int, strip: Path | None = None):
    """An mp4 of the test episode of this seed, ended as evaluate() ends it (at the step limit or
    the first fail); with strip, also a PNG of STRIP_FRAMES of its frames side by side (first to
    last), each labelled with its step. Returns whether the episode ended in success."""
    env = run.make_one(run.cfg.eval_volume, render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    frames = []
    while True:
        frames.append(np.asarray(env.unwrapped.render().cpu().numpy()[0], dtype=np.uint8))
        obs, _, term, trunc, info = env.step(predict(obs))
        if term or trunc or bool(info.get("fail", False)):
            frames.append(np.asarray(env.unwrapped.render().cpu().numpy()[0], dtype=np.uint8))
            break
    env.close()
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), 20, (w, h))
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    if strip is not None:
        steps = np.linspace(0, len(frames) - 1, STRIP_FRAMES).round().astype(int)
        tiles = []
        for step in steps:
            tile = cv2.cvtColor(frames[step], cv2.COLOR_RGB2BGR)
            tile = cv2.resize(tile, (round(w * STRIP_HEIGHT / h), STRIP_HEIGHT), interpolation=cv2.INTER_AREA)
            cv2.putText(tile, f"step {step}", (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1)
            tiles.append(tile)
        cv2.imwrite(str(strip), np.concatenate(tiles, axis=1))
    return bool(info["success"]) and not bool(info.get("fail", False))


def as_model_sees(space):
    """An env's observation space as SB3 stores it in a model: image spaces channel-first (SB3
    transposes H x W x C images at training and again in predict()), everything else unchanged."""
    if isinstance(space, spaces.Dict):
        return spaces.Dict({key: as_model_sees(sub) for key, sub in space.spaces.items()})
    if is_image_space(space) and not is_image_space_channels_first(space):
        return VecTransposeImage.transpose_space(space)
    return space


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="a run folder (with config.yaml)")
    p.add_argument("--env-id", default=None, help="another task (same observation and action spaces)")
    p.add_argument("--randomization", default=None, help="a preset, a variable or comma-separated variables")
    p.add_argument("--volume", default=None, help="test volume (default: the run's eval_volume)")
    p.add_argument("--grasp-mode", default=None, choices=["attach", "physical"])
    p.add_argument("--episodes", type=int, default=50)
    p.add_argument("--video", type=int, default=2, help="episodes to record as mp4")
    p.add_argument("--failure-videos", type=int, default=0, help="the first N failed test episodes to record (mp4 + strip PNG)")
    p.add_argument("--binary-jaw", action="store_true",
                   help="test with the jaw command as a switch (BinaryJawActions), whether or not the run trained with it")
    p.add_argument("--demo-starts", default=None, metavar="BACKS",
                   help="comma-separated steps before the demos' ends to also test from (e.g. 10,20,40)")
    p.add_argument("--demo-episodes", type=int, default=20, help="episodes from each --demo-starts offset")
    p.add_argument("--demos", default=None, help="the demo file of --demo-starts (default: the run's demos)")
    p.add_argument("--demo-hold", type=int, default=None,
                   help="steps a demo-start episode lasts past the demo's end (default: the run's curriculum_hold, else 50)")
    p.add_argument("--obstacle-shield", type=float, default=None, metavar="METRES",
                   help="test through the obstacle safety layer with this clearance, 0 without one (default: as the run trained)")
    p.add_argument("--obstacle-shield-climb", action=argparse.BooleanOptionalAction, default=None,
                   help="the safety layer with (or --no-: without) its climb (default: as the run trained)")
    p.add_argument("--last", action="store_true",
                   help="test a keep_best run's last policy (last_model.zip) instead of the kept one (final_model.zip)")
    p.add_argument("--online-actor", action="store_true",
                   help="a policy_average run: test the actor itself (the one training explored with) instead of "
                        "the running average of its weights that the run's tests act with")
    p.add_argument("--seed", type=int, default=EVAL_SEED_BASE * 3, help="first test seed")
    p.add_argument("--out", default=None, help="default: <run>/eval")
    a = p.parse_args(argv)
    if a.demo_starts is not None:
        try:
            a.demo_starts = [int(b) for b in a.demo_starts.split(",")]
        except ValueError:
            p.error(f"--demo-starts: comma-separated whole numbers of steps, got {a.demo_starts!r}")
    if a.episodes < 0 or a.demo_episodes < 1:
        p.error("--episodes must be >= 0 and --demo-episodes >= 1")
    with renderer_held():  # one renderer for the probe, the test env and each video env in turn
        return evaluate_run(a)


def evaluate_run(a) -> dict:
    cfg, model, norm = load_run(a.run, last=a.last)
    averaged = hasattr(model.policy, "act_with_average")  # ddpg_her's AveragedActor policies
    if a.online_actor:
        if not averaged:
            raise RunError("--online-actor: this run's tests act with its actor already (it trained without policy_average)")
        model.policy.act_with_average = False
    for key in ("env_id", "grasp_mode"):
        if getattr(a, key) is not None:
            setattr(cfg, key, getattr(a, key))
    if a.randomization is not None:
        cfg.randomization = from_text(a.randomization)
    if a.volume is not None:
        cfg.eval_volume = a.volume
    if a.obstacle_shield is not None:
        cfg.obstacle_shield = a.obstacle_shield
    if a.obstacle_shield_climb is not None:
        cfg.obstacle_shield_climb = a.obstacle_shield_climb
    if not getattr(cfg, "obstacle_shield", 0.0):
        if a.obstacle_shield_climb:
            raise RunError("--obstacle-shield-climb changes the safety layer: test with --obstacle-shield > 0")
        cfg.obstacle_shield_climb = False  # no layer, no climb
    run = Run(cfg, out=a.run)
    if a.binary_jaw and run.wrap_env is not BinaryJawActions:  # a run that trained with it has it already
        inner = run.wrap_env
        run.wrap_env = lambda env: BinaryJawActions(inner(env) if inner else env)
    probe = run.make_one(cfg.eval_volume)
    if as_model_sees(probe.observation_space) != model.observation_space or probe.action_space != model.action_space:
        raise RunError(f"{cfg.env_id} (these settings) has other observation/action spaces than the model was trained on")
    probe.close()

    def predict(obs):
        if norm is not None:
            obs = norm.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    demos = None
    if a.demo_starts:
        demos = repo_path(a.demos or getattr(cfg, "demos", None))
        if demos is None:
            raise RunError("--demo-starts needs demos: the run trained without any, so name a file with --demos")
    out = Path(a.out or Path(a.run) / "eval")
    out.mkdir(parents=True, exist_ok=True)
    rows = evaluate(predict, lambda: run.make_one(cfg.eval_volume), a.episodes, seed_base=a.seed) if a.episodes else []
    actor = ("online" if a.online_actor else "average") if averaged else None
    summary = dict(run=str(a.run), policy="last" if a.last else "final", actor=actor, env_id=cfg.env_id, randomization=cfg.randomization, volume=cfg.eval_volume,
                   obstacle_shield=getattr(cfg, "obstacle_shield", 0.0),
                   obstacle_shield_climb=getattr(cfg, "obstacle_shield_climb", False),
                   binary_jaw=bool(a.binary_jaw or getattr(cfg, "binary_jaw", False)), **(summarise(rows) if rows else {}))
    if rows:
        atomic_write_csv(out / "episodes.csv", rows)
    if demos is not None:
        hold = a.demo_hold or getattr(cfg, "curriculum_hold", None) or 50
        env = run.make_one(cfg.eval_volume)
        try:
            starts = evaluate_from_demo_states(predict, env, demos, a.demo_starts, a.demo_episodes, hold, seed_base=a.seed)
        finally:
            env.close()
        atomic_write_csv(out / "demo_starts.csv", starts)
        summary["demo_starts"] = {}
        for back in a.demo_starts:
            part = [r for r in starts if r["back"] == back]
            summary["demo_starts"][str(back)] = dict(success_at_end=float(np.mean([r["success_at_end"] for r in part])),
                                                     fail_once=float(np.mean([r["fail_once"] for r in part])), episodes=len(part))
        summary["demo_starts_file"], summary["demo_hold"] = str(demos), hold
    videos = []
    for i in range(min(a.video, a.episodes)):
        path = out / f"video_{a.seed + i}.mp4"
        record_video(predict, run, path, a.seed + i)
        videos.append(str(path))
    summary["videos"] = videos
    failed = [r["seed"] for r in rows if not r["success_at_end"]][:a.failure_videos]
    summary["failure_videos"] = []
    for seed in failed:
        path = out / f"video_{seed}.mp4"
        if record_video(predict, run, path, seed, strip=out / f"strip_{seed}.png"):
            raise RunError(f"test episode {seed} failed in the evaluation but succeeded when recorded: the run is not deterministic")
        summary["failure_videos"].append(str(path))
    atomic_write_json(out / "eval.json", summary, default=str)
    print(json.dumps(summary, indent=2, default=str))
    return summary


if __name__ == "__main__":
    main()
