"""Demonstrations: generation (python -m rlman_ms.demos.generate) and loading for learning.

Files are ManiSkill's trajectory format (RecordEpisode): <name>.h5 with groups traj_N and
<name>.json with env_info and episodes. The loaders check the files against each other and
against the env they are used with, and turn them into transitions or the goal-dict form HER
needs.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import h5py
import numpy as np
import torch

import rlman_ms
from rlman_ms.utils.files import atomic_write_json, sha256, staging_dir
from rlman_ms.wrappers import below_action_wrappers

ENV_PREFIX = "rlman_ms:"
"""Env ids in our demo files carry this gymnasium module prefix, so that ManiSkill's replay
tool (which only imports ManiSkill's own envs) imports rlman_ms before gym.make."""


class DemoFileError(ValueError):
    """A demonstration file is missing, corrupt, inconsistent or does not match the env."""


def bare_env_id(env_id: str) -> str:
    return env_id.split(":", 1)[1] if ":" in env_id else env_id


@dataclass
class Trajectories:
    path: Path
    env_id: str
    env_kwargs: dict
    control_mode: str
    obs_mode: str
    episodes: list  # json episode records
    h5: h5py.File
    action_dim: Optional[int] = None
    """Width the actions must have (the env's action space), when known."""

    def __len__(self):
        return len(self.episodes)

    def episode(self, i: int, need_env_states: bool = False) -> dict:
        """Episode i's arrays (actions, terminated, truncated, and success, fail, rewards, obs,
        env_states where recorded), checked: readable, consistent lengths, finite values, the
        expected action width, env states when need_env_states. A DemoFileError names the file,
        the episode and the problem otherwise."""
        eid = self.episodes[i]["episode_id"]
        where = f"{self.path}: episode {eid}"
        try:
            group = self.h5[f"traj_{eid}"]
            out = {k: group[k][()] for k in ("actions", "terminated", "truncated", "success", "fail", "rewards") if k in group}
            if "obs" in group:
                out["obs"] = _read(group["obs"])
            if "env_states" in group:
                out["env_states"] = _read(group["env_states"])
        except (OSError, RuntimeError, KeyError, ValueError) as e:
            raise DemoFileError(f"{where}: unreadable, the file is corrupt ({e})") from None
        _check_episode(out, where, self.action_dim, need_env_states)
        return out

    def close(self):
        self.h5.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _read(node):
    if isinstance(node, h5py.Dataset):
        return node[()]
    return {k: _read(v) for k, v in node.items()}


def _check_episode(ep: dict, where: str, action_dim: Optional[int], need_env_states: bool) -> None:
    actions = ep.get("actions")
    if actions is None:
        raise DemoFileError(f"{where}: no actions")
    if actions.ndim != 2 or actions.dtype.kind not in "iuf":
        raise DemoFileError(f"{where}: actions must be a (steps, width) array of numbers, got {actions.dtype} of shape {actions.shape}")
    if action_dim is not None and actions.shape[1] != action_dim:
        raise DemoFileError(f"{where}: actions are {actions.shape[1]} wide, the env's action space is {action_dim} wide "
                            "(recorded in another control mode than the json says?)")
    n = actions.shape[0]
    for key in ("terminated", "truncated", "success", "fail", "rewards"):
        if key in ep and ep[key].shape[:1] != (n,):
            raise DemoFileError(f"{where}: {key} has {ep[key].shape[0]} entries for {n} actions")
    arrays = [("actions", actions)] + [(k, ep[k]) for k in ("rewards",) if k in ep]
    if isinstance(ep.get("obs"), np.ndarray):
        if ep["obs"].shape[0] != n + 1:
            raise DemoFileError(f"{where}: {ep['obs'].shape[0]} observations for {n} actions (needs one more)")
        arrays.append(("obs", ep["obs"]))
    for key, arr in arrays:
        if arr.dtype.kind == "f" and not np.isfinite(arr).all():
            bad = np.argwhere(~np.isfinite(arr))[0]
            raise DemoFileError(f"{where}: {key} holds a non-finite value (NaN or inf) at step {bad[0]}")
    if need_env_states and "env_states" not in ep:
        raise DemoFileError(f"{where}: no env_states (record with RecordEpisode(..., save_trajectory=True) and env states)")


def load_trajectories(path, env_id: Optional[str] = None, obs_mode: Optional[str] = None,
                      control_mode: Optional[str] = None, action_dim: Optional[int] = None) -> Trajectories:
    """Open a trajectory .h5 (and its .json), checking that they agree with each other and,
    where given, with the env id, obs mode, control mode and action width they will be used
    with (each episode's content is checked as it is read: Trajectories.episode)."""
    h5_path = Path(path)
    if h5_path.suffix != ".h5":
        raise DemoFileError(f"{h5_path}: expected a .h5 trajectory file")
    json_path = h5_path.with_suffix(".json")
    for p in (h5_path, json_path):
        if not p.is_file():
            raise DemoFileError(f"demonstration file not found: {p}")
    try:
        meta = json.loads(json_path.read_text())
    except json.JSONDecodeError as e:
        raise DemoFileError(f"{json_path}: not valid JSON ({e})") from None
    try:
        h5 = h5py.File(h5_path, "r")
        keys = list(h5.keys())
    except OSError as e:
        raise DemoFileError(f"{h5_path}: corrupt or truncated HDF5 file ({e})") from None
    if "env_info" not in meta or "episodes" not in meta:
        h5.close()
        raise DemoFileError(f"{json_path}: not a ManiSkill trajectory json (needs env_info and episodes)")
    file_env = bare_env_id(meta["env_info"]["env_id"])
    if file_env not in rlman_ms.ENV_IDS:
        h5.close()
        raise DemoFileError(f"{json_path}: unknown env id {file_env!r}; rlman_ms envs are {list(rlman_ms.ENV_IDS)}")
    if env_id is not None and bare_env_id(env_id) != file_env:
        h5.close()
        raise DemoFileError(f"{h5_path} holds {file_env} demos, not {bare_env_id(env_id)}")
    episodes = meta["episodes"]
    if not isinstance(episodes, list) or not all(isinstance(e, dict) and "episode_id" in e for e in episodes):
        h5.close()
        raise DemoFileError(f"{json_path}: 'episodes' must be a list of records with an episode_id")
    missing = [e["episode_id"] for e in episodes if f"traj_{e['episode_id']}" not in keys]
    if missing or len(keys) != len(episodes):
        h5.close()
        raise DemoFileError(
            f"{json_path} does not match {h5_path.name}: {len(episodes)} episodes in the json, "
            f"{len(keys)} in the h5" + (f", missing traj_{missing[0]}" if missing else ""))
    for e in episodes:
        try:
            n = h5[f"traj_{e['episode_id']}"]["actions"].shape[0]
        except (OSError, RuntimeError, KeyError) as err:
            h5.close()
            raise DemoFileError(f"{h5_path}: episode {e['episode_id']} is unreadable ({err})") from None
        if "elapsed_steps" in e and e["elapsed_steps"] != n:
            h5.close()
            raise DemoFileError(f"{json_path} does not match {h5_path.name}: episode {e['episode_id']} has "
                                f"{e['elapsed_steps']} steps in the json and {n} actions in the h5")
    modes = {e.get("control_mode") for e in episodes}
    file_control = modes.pop() if len(modes) == 1 else meta["env_info"]["env_kwargs"].get("control_mode")
    file_obs = meta["env_info"]["env_kwargs"].get("obs_mode", "state")
    if control_mode is not None and control_mode != file_control:
        h5.close()
        raise DemoFileError(f"{h5_path} was recorded in control mode {file_control!r}, the env uses {control_mode!r}; "
                            f"convert it with python -m rlman_ms.replay --traj-path {h5_path} -c {control_mode} --save-traj")
    if obs_mode is not None and obs_mode != file_obs:
        h5.close()
        raise DemoFileError(f"{h5_path} holds {file_obs!r} observations, the env uses {obs_mode!r}; "
                            f"convert it with python -m rlman_ms.replay --traj-path {h5_path} -o {obs_mode} --save-traj")
    return Trajectories(h5_path, file_env, meta["env_info"]["env_kwargs"], file_control, file_obs, episodes, h5, action_dim)


def _action_dim(env) -> int:
    return int(env.unwrapped._orig_single_action_space.shape[-1])


def load_transitions(path, env) -> dict:
    """Flat transitions (obs, action, reward, next_obs, done) of a trajectory file, checked
    against env (a ManiSkill env, possibly wrapped). obs must be flat state vectors."""
    u = env.unwrapped
    traj = load_trajectories(path, env_id=u.spec.id if u.spec else None, obs_mode=u.obs_mode, control_mode=u.control_mode,
                             action_dim=_action_dim(env))
    obs, act, rew, nxt, done = [], [], [], [], []
    try:
        for i in range(len(traj)):
            ep = traj.episode(i)
            if "obs" not in ep or isinstance(ep["obs"], dict):
                raise DemoFileError(f"{traj.path}: transitions need flat state observations (obs_mode='state')")
            o, a = ep["obs"], ep["actions"]
            if obs and o.shape[1:] != obs[0].shape[1:]:
                raise DemoFileError(f"{traj.path}: episode {traj.episodes[i]['episode_id']} has observations of width "
                                    f"{o.shape[1:]}, the first episode {obs[0].shape[1:]}")
            obs.append(o[:-1]); nxt.append(o[1:]); act.append(a)
            rew.append(ep["rewards"] if "rewards" in ep else np.zeros(len(a), np.float32))
            d = ep["terminated"] | ep["truncated"]
            done.append(d)
    finally:
        traj.close()
    return dict(obs=np.concatenate(obs), action=np.concatenate(act), reward=np.concatenate(rew),
                next_obs=np.concatenate(nxt), done=np.concatenate(done))


def load_goal_transitions(path, env) -> dict:
    """Transitions in the goal-dict form HER uses, for a goal-conditioned env
    (rlman_ms.learning.GoalEnvWrapper): observation / achieved_goal / desired_goal and their
    next_ values, action, reward (the env's), done (last step of each episode), success.

    Each episode is re-run in env: reset to its seed, set to its first recorded env state, then
    stepped with the file's actions, so the observations and goals are exactly what the env
    gives for them (the file's own obs mode does not matter; its control mode must be the env's).
    """
    goal_env = below_action_wrappers(env)  # env steps (its action wrappers apply); goal_env observes
    if not (hasattr(goal_env, "observation_from_env") and hasattr(goal_env, "compute_reward")):  # a GoalEnvWrapper
        raise TypeError("load_goal_transitions needs a GoalEnvWrapper env (rlman_ms.learning.make_env(..., kind='goal'))")
    u = env.unwrapped
    traj = load_trajectories(path, env_id=u.spec.id if u.spec else None, control_mode=u.control_mode, action_dim=_action_dim(env))
    keys = ("observation", "achieved_goal", "desired_goal")
    out = {k: [] for k in (*keys, *(f"next_{k}" for k in keys), "action", "reward", "done", "success")}
    try:
        for i in range(len(traj)):
            ep = traj.episode(i)
            obs, _ = env.reset(seed=traj.episodes[i].get("episode_seed"))
            if "env_states" in ep:
                u.set_state_dict(index_state(ep["env_states"], 0))
                obs = goal_env.observation_from_env()
            n = ep["actions"].shape[0]
            for t, action in enumerate(ep["actions"]):
                nxt, reward, _, _, info = env.step(action)
                for k in keys:
                    out[k].append(obs[k])
                    out[f"next_{k}"].append(nxt[k])
                out["action"].append(action)
                out["reward"].append(reward)
                out["done"].append(t == n - 1)
                out["success"].append(bool(info["success"]))
                obs = nxt
    finally:
        traj.close()
    return {k: np.asarray(v, dtype=np.float32 if k not in ("done", "success") else bool) for k, v in out.items()}


def convert(path, control_mode: str, obs_mode: str = "state", out_dir=None) -> Path:
    """Convert a trajectory file to another control (and obs) mode with ManiSkill's replay tool,
    in a fresh process; returns the new .h5 (beside the input, or in out_dir).

    The tool writes into a staging folder; the result is moved into place only once it holds
    every episode of the source, and a manifest beside it records the source's checksum and
    episode count. An earlier conversion is reused only when its manifest matches the source
    as it is now and the file loads with all its episodes; otherwise it is redone."""
    src = Path(path)
    with load_trajectories(src) as traj:  # the checks, with clear errors, before the tool runs
        episodes = len(traj)
    dest = Path(out_dir) if out_dir is not None else src.parent
    target = dest / f"{src.stem}.{obs_mode}.{control_mode}.physx_cpu.h5"
    manifest_path = target.with_suffix(".manifest.json")
    manifest = dict(source=src.name, source_sha256=sha256(src), episodes=episodes, control_mode=control_mode, obs_mode=obs_mode)
    if _conversion_reusable(target, manifest_path, manifest):
        return target
    manifest_path.unlink(missing_ok=True)  # from here on, what is at target is not trusted
    with staging_dir(dest) as tmp:
        for p in (src, src.with_suffix(".json")):
            shutil.copy(p, tmp / p.name)  # the tool writes beside its input
        cmd = [sys.executable, "-m", "rlman_ms.replay", "--traj-path", str(tmp / src.name), "-o", obs_mode, "-c", control_mode, "--save-traj"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        produced = tmp / target.name
        if done.returncode != 0 or not produced.is_file():
            raise DemoFileError(f"converting {src} to {control_mode} failed:\n{done.stderr[-2000:]}")
        with load_trajectories(produced, control_mode=control_mode) as out:
            if len(out) != episodes:
                raise DemoFileError(f"converting {src} to {control_mode}: {len(out)} of its {episodes} episodes replayed "
                                    "successfully; the rest failed in the new control mode")
        os.replace(produced.with_suffix(".json"), target.with_suffix(".json"))
        os.replace(produced, target)
    atomic_write_json(manifest_path, manifest)
    return target


def _conversion_reusable(target: Path, manifest_path: Path, manifest: dict) -> bool:
    if not (target.is_file() and manifest_path.is_file()):
        return False
    try:
        if json.loads(manifest_path.read_text()) != manifest:
            return False
        with load_trajectories(target, control_mode=manifest["control_mode"]) as traj:
            return len(traj) == manifest["episodes"]
    except (DemoFileError, json.JSONDecodeError, OSError):
        return False


def index_state(states, t: int):
    """Step t of an episode's nested env-state arrays, as the (1, ...) tensors set_state_dict takes."""
    if isinstance(states, dict):
        return {k: index_state(v, t) for k, v in states.items()}
    return torch.as_tensor(states[t : t + 1])
