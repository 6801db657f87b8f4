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
    """Transitions in the goal-dict form HER uses: observation, achieved_goal, desired_goal
    (and their next_ values), action, done. The goals come from replaying the recorded env
    states through env (env.achieved_goal / env.desired_goal), so they are exactly the task's."""

    u = env.unwrapped
    traj = load_trajectories(path, env_id=u.spec.id if u.spec else None, obs_mode=u.obs_mode, control_mode=u.control_mode)
    out = {k: [] for k in ("observation", "achieved_goal", "desired_goal", "next_observation",
                           "next_achieved_goal", "next_desired_goal", "action", "done")}
    try:
        for i in range(len(traj)):
            ep = traj.episode(i)
            if "env_states" not in ep:
                raise DemoFileError(f"{traj.path}: goal transitions need recorded env states")
            states = ep["env_states"]
            n = ep["actions"].shape[0]
            u.reset(seed=traj.episodes[i].get("episode_seed"))
            ach, des = [], []
            for t in range(n + 1):
                u.set_state_dict(_index_state(states, t))
                ach.append(u.achieved_goal()[0].cpu().numpy())
                des.append(u.desired_goal()[0].cpu().numpy())
            ach, des = np.stack(ach), np.stack(des)
            o = ep["obs"]
            out["observation"].append(o[:-1]); out["next_observation"].append(o[1:])
            out["achieved_goal"].append(ach[:-1]); out["next_achieved_goal"].append(ach[1:])
            out["desired_goal"].append(des[:-1]); out["next_desired_goal"].append(des[1:])
            out["action"].append(ep["actions"]); out["done"].append(ep["terminated"] | ep["truncated"])
    finally:
        traj.close()
    return {k: np.concatenate(v) for k, v in out.items()}


def _index_state(states, t):
    import torch

    if isinstance(states, dict):
        return {k: _index_state(v, t) for k, v in states.items()}
    return torch.as_tensor(states[t : t + 1])
