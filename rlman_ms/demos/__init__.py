"""Demonstrations: generation (python -m rlman_ms.demos.generate) and loading for learning.

Files are ManiSkill's trajectory format (RecordEpisode): <name>.h5 with groups traj_N and
<name>.json with env_info and episodes. The loaders check the files against each other and
against the env they are used with, and turn them into transitions or the goal-dict form HER
needs.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import h5py
import numpy as np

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

    def __len__(self):
        return len(self.episodes)

    def episode(self, i: int) -> dict:
        group = self.h5[f"traj_{self.episodes[i]['episode_id']}"]
        out = {k: group[k][()] for k in ("actions", "terminated", "truncated") if k in group}
        for k in ("success", "fail", "rewards"):
            if k in group:
                out[k] = group[k][()]
        if "obs" in group:
            out["obs"] = _read(group["obs"])
        if "env_states" in group:
            out["env_states"] = _read(group["env_states"])
        return out

    def close(self):
        self.h5.close()


def _read(node):
    if isinstance(node, h5py.Dataset):
        return node[()]
    return {k: _read(v) for k, v in node.items()}


def load_trajectories(path, env_id: Optional[str] = None, obs_mode: Optional[str] = None,
                      control_mode: Optional[str] = None) -> Trajectories:
    """Open a trajectory .h5 (and its .json), checking that they agree with each other and,
    where given, with the env id, obs mode and control mode they will be used with."""
    import rlman_ms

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
    missing = [e["episode_id"] for e in episodes if f"traj_{e['episode_id']}" not in keys]
    if missing or len(keys) != len(episodes):
        h5.close()
        raise DemoFileError(
            f"{json_path} does not match {h5_path.name}: {len(episodes)} episodes in the json, "
            f"{len(keys)} in the h5" + (f", missing traj_{missing[0]}" if missing else ""))
    for e in episodes:
        n = h5[f"traj_{e['episode_id']}"]["actions"].shape[0]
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
    return Trajectories(h5_path, file_env, meta["env_info"]["env_kwargs"], file_control, file_obs, episodes, h5)


def load_transitions(path, env) -> dict:
    """Flat transitions (obs, action, reward, next_obs, done) of a trajectory file, checked
    against env (a ManiSkill env, possibly wrapped). obs must be flat state vectors."""
    u = env.unwrapped
    traj = load_trajectories(path, env_id=u.spec.id if u.spec else None, obs_mode=u.obs_mode, control_mode=u.control_mode)
    obs, act, rew, nxt, done = [], [], [], [], []
    try:
        for i in range(len(traj)):
            ep = traj.episode(i)
            if "obs" not in ep or isinstance(ep["obs"], dict):
                raise DemoFileError(f"{traj.path}: transitions need flat state observations (obs_mode='state')")
            o, a = ep["obs"], ep["actions"]
            if o.shape[0] != a.shape[0] + 1:
                raise DemoFileError(f"{traj.path}: episode {i} has {o.shape[0]} observations for {a.shape[0]} actions")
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
    from rlman_ms.learning import GoalEnvWrapper

    if not isinstance(env, GoalEnvWrapper):
        raise TypeError("load_goal_transitions needs a GoalEnvWrapper env (rlman_ms.learning.make_env(..., kind='goal'))")
    u = env.unwrapped
    traj = load_trajectories(path, env_id=u.spec.id if u.spec else None, control_mode=u.control_mode)
    keys = ("observation", "achieved_goal", "desired_goal")
    out = {k: [] for k in (*keys, *(f"next_{k}" for k in keys), "action", "reward", "done", "success")}
    try:
        for i in range(len(traj)):
            ep = traj.episode(i)
            obs, _ = env.reset(seed=traj.episodes[i].get("episode_seed"))
            if "env_states" in ep:
                u.set_state_dict(_index_state(ep["env_states"], 0))
                obs = env.observation_from_env()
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
    in a fresh process; returns the new .h5 (beside the input, or in out_dir). Reuses an
    earlier conversion."""
    import shutil
    import subprocess
    import sys

    src = Path(path)
    load_trajectories(src).close()  # the checks, with clear errors, before the tool runs
    if out_dir is not None:
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        for p in (src, src.with_suffix(".json")):
            if not (out_dir / p.name).is_file():
                shutil.copy(p, out_dir / p.name)
        src = out_dir / src.name
    target = src.with_name(f"{src.stem}.{obs_mode}.{control_mode}.physx_cpu.h5")
    if not target.is_file():
        cmd = [sys.executable, "-m", "rlman_ms.replay", "--traj-path", str(src), "-o", obs_mode, "-c", control_mode, "--save-traj"]
        done = subprocess.run(cmd, capture_output=True, text=True)
        if done.returncode != 0 or not target.is_file():
            raise DemoFileError(f"converting {src} to {control_mode} failed:\n{done.stderr[-2000:]}")
    return target


def _index_state(states, t):
    import torch

    if isinstance(states, dict):
        return {k: _index_state(v, t) for k, v in states.items()}
    return torch.as_tensor(states[t : t + 1])
