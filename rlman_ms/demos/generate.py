"""Record scripted demonstrations in ManiSkill's trajectory format.

    python -m rlman_ms.demos.generate --env-id RlmanPickRail-v1 --num-episodes 50

Runs the task's scripted expert in pd_joint_pos (the expert plans in the task's default
control mode; its steps become the joint targets of the same IK), records with ManiSkill's
RecordEpisode with env states, keeps successful episodes only (seeds from --seed upwards, each
episode's seed in the json), and writes demos/<env-id>/scripted/trajectory.h5 + .json.

An episode ends a few steps after the goal is first met; with --hold-to-horizon the expert
steps on to the task's step limit and an episode is kept only if the goal still holds at its
last step: demos that show holding the goal as well as reaching it, as a test episode judges it
at its last step (docs/learning.md).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import gymnasium as gym
from tqdm import tqdm

import rlman_ms
from rlman_ms.demos import ENV_PREFIX
from rlman_ms.experts import make_expert
from rlman_ms.randomization import from_text
from rlman_ms.utils.files import atomic_write_text, staging_dir

SETTLE_STEPS = 3
GRASP_TASKS = ("RlmanPickRail-v1", "RlmanPickPlaceRail-v1", "RlmanRetrieveRailKidney-v1", "RlmanPickPlaceRailObstacles-v1")


def env_kwargs_for(env_id: str, randomization=None, volume="full", grasp_mode=None) -> dict:
    kwargs = dict(obs_mode="state", control_mode="pd_joint_pos", sim_backend="physx_cpu", volume=volume)
    if randomization is not None:
        kwargs["randomization"] = randomization
    if grasp_mode is not None:
        if env_id not in GRASP_TASKS:
            raise ValueError(f"--grasp-mode applies to the grasping tasks {list(GRASP_TASKS)}, not {env_id}")
        kwargs["grasp_mode"] = grasp_mode
    return kwargs


def generate(env_id: str, num_episodes: int, out_dir: Path, randomization=None, volume="full", grasp_mode=None,
             save_video=False, seed=0, max_attempts=None, overwrite=False, hold_to_horizon=False) -> dict:
    """Record num_episodes successful expert episodes into out_dir/trajectory.{h5,json}. The
    files are written in a staging folder and moved into place only when complete, so an
    interrupted run leaves what was there intact; an existing trajectory is replaced only with
    overwrite=True (FileExistsError otherwise). hold_to_horizon=True records every episode to the
    task's step limit and keeps those whose goal is still met at the last step."""
    if env_id not in rlman_ms.ENV_IDS:
        raise ValueError(f"unknown env id {env_id!r}: rlman_ms envs are {list(rlman_ms.ENV_IDS)}")
    if not isinstance(num_episodes, int) or isinstance(num_episodes, bool) or num_episodes < 1:
        raise ValueError(f"num_episodes must be a positive integer, got {num_episodes!r}")
    kwargs = env_kwargs_for(env_id, randomization, volume, grasp_mode)
    out_dir = Path(out_dir)
    existing = [p for p in (out_dir / "trajectory.h5", out_dir / "trajectory.json") if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]} exists; pass overwrite=True (--overwrite) to replace it")
    with staging_dir(out_dir) as tmp:
        result = _record(env_id, kwargs, num_episodes, tmp, save_video, seed, max_attempts, hold_to_horizon)
        if result["kept"] == 0:
            raise RuntimeError(f"{env_id}: the expert succeeded in none of {result['tried']} episodes; nothing written")
        _mark_env_id(tmp / "trajectory.json")
        os.replace(tmp / "trajectory.h5", out_dir / "trajectory.h5")
        os.replace(tmp / "trajectory.json", out_dir / "trajectory.json")
        for video in tmp.glob("*.mp4"):
            os.replace(video, out_dir / video.name)
    result["path"] = str(out_dir / "trajectory.h5")
    return result


def _record(env_id, kwargs: dict, num_episodes, out_dir: Path, save_video, seed, max_attempts, hold_to_horizon=False) -> dict:
    from mani_skill.utils.wrappers.record import RecordEpisode

    # (the renderer stays on, so the replay tool can convert these files to rgb observations)
    env = gym.make(env_id, **kwargs, **(dict(render_mode="rgb_array") if save_video else {}))
    max_steps = gym.spec(env_id).max_episode_steps
    env = RecordEpisode(env, output_dir=str(out_dir), trajectory_name="trajectory", save_trajectory=True,
                        save_video=save_video, save_on_reset=False, record_reward=True, video_fps=20,
                        max_steps_per_video=max_steps, source_type="scripted",
                        source_desc=f"rlman_ms.experts scripted expert for {env_id}"
                                    + (", stepped on to the step limit" if hold_to_horizon else ""))
    expert = make_expert(env_id)
    max_attempts = max_attempts or 4 * num_episodes
    kept, tried, failed_seeds = 0, 0, []
    bar = tqdm(total=num_episodes, desc=f"{env_id} demos", unit="ep")
    while kept < num_episodes and tried < max_attempts:
        episode_seed = seed + tried
        tried += 1
        env.reset(seed=episode_seed)
        info, after_success = {}, 0
        for _ in range(max_steps):
            _, _, term, trunc, info = env.step(expert(env))
            if bool(info["success"][0]):
                after_success += 1
            # A few steps past the first success let the expert settle well inside the success
            # region, so replays (which judge the last step) do not hinge on a borderline step.
            if (after_success > SETTLE_STEPS and not hold_to_horizon) or bool(trunc.any()) \
                    or (bool(term.any()) and not bool(info["success"][0])):
                break
        ok = bool(info["success"][0])
        env.flush_trajectory(save=ok)
        if save_video:
            env.flush_video(save=ok)
        if ok:
            kept += 1
            bar.update(1)
        else:
            failed_seeds.append(episode_seed)
    bar.close()
    env.close()
    return dict(env_id=env_id, kept=kept, tried=tried, failed_seeds=failed_seeds)


def _mark_env_id(json_path: Path):
    # ManiSkill's replay tool gym.make()s env_info.env_id after importing only ManiSkill's envs;
    # gymnasium's "module:id" form makes it import rlman_ms first.
    meta = json.loads(json_path.read_text())
    env_id = meta["env_info"]["env_id"]
    if not env_id.startswith(ENV_PREFIX):
        meta["env_info"]["env_id"] = ENV_PREFIX + env_id
    atomic_write_text(json_path, json.dumps(meta, indent=2))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env-id", required=True, choices=list(rlman_ms.ENV_IDS))
    parser.add_argument("--num-episodes", type=int, default=50)
    parser.add_argument("--randomization", default=None, help='a preset E1..E6 or comma-separated variables')
    parser.add_argument("--volume", default="full", choices=["full", "train", "test"])
    parser.add_argument("--grasp-mode", default=None, choices=["attach", "physical"])
    parser.add_argument("--save-video", action="store_true")
    parser.add_argument("--seed", type=int, default=0, help="first episode seed")
    parser.add_argument("--out", default=None, help="output folder (default demos/<env-id>/scripted)")
    parser.add_argument("--overwrite", action="store_true", help="replace a trajectory already in the output folder")
    parser.add_argument("--hold-to-horizon", action="store_true",
                        help="step the expert on to the task's step limit; keep episodes whose goal holds at the last step")
    args = parser.parse_args(argv)
    if args.num_episodes < 1:
        parser.error(f"--num-episodes must be at least 1, got {args.num_episodes}")
    rand = from_text(args.randomization)
    out = Path(args.out) if args.out else Path("demos") / args.env_id / "scripted"
    try:
        result = generate(args.env_id, args.num_episodes, out, rand, args.volume, args.grasp_mode, args.save_video,
                          args.seed, overwrite=args.overwrite, hold_to_horizon=args.hold_to_horizon)
    except (FileExistsError, ValueError) as e:
        parser.exit(2, f"{parser.prog}: error: {e}\n")
    print(f"{result['env_id']}: kept {result['kept']} successful episodes of {result['tried']} tried -> {result['path']}")
    if result["failed_seeds"]:
        print(f"expert failed on seeds {result['failed_seeds']}")
    return 0 if result["kept"] == args.num_episodes else 1


if __name__ == "__main__":
    sys.exit(main())
