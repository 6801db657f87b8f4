"""Wrappers of single experiments (not part of the task interface): the image DQN's discrete tool
steps, its shaped reward and the training-time simulator quantities its auxiliary loss reads;
the jaw switch of DDPG+HER's binary_jaw."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch

from rlman_ms.wrappers import EndoscopeGreyWrapper

REGRESSED_PARTS = ("offset", "tool", "goal")  # the parts the linear aux head reads out
AUX_PARTS = REGRESSED_PARTS + ("pixels",)
"""What dqn_image's auxiliary loss can train the encoder on. Read out by its linear aux head, 3
numbers each: the tool-to-target offset (g - p) / omega, and the tool tip's and the target's
positions (p - p_home) / omega, the env's normalisation. "pixels": where the target and the tool
tip appear in each view's frame (EndoscopeGreyWrapper.frame_coords, 4 numbers per view), which
supervises the keypoint maps themselves (keypoint_map_kl), not the head."""


def find_wrapper(env, cls):
    """The first wrapper of type cls in env's stack."""
    while not isinstance(env, cls):
        if not hasattr(env, "env"):
            raise TypeError(f"no {cls.__name__} under {type(env).__name__}")
        env = env.env
    return env


class DiscreteStepActions(gym.ActionWrapper):
    """The paper's DQN action set for reach in pd_ee_delta_pos: a step along +x, -x, +y, -y,
    +z, -z, or stay; the jaws stay open. The step is step_fraction of sigma: with full steps
    (5 mm) the reachable points form a 5 mm lattice whose cells' centres lie 4.3 mm from every
    corner, beyond the 3 mm success radius; half steps (2.5 mm, at most 2.2 mm off) reach every
    target."""

    DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [0, 0, 0]], dtype=np.float32)

    def __init__(self, env: gym.Env, step_fraction: float = 0.5):
        super().__init__(env)
        mode = env.unwrapped.control_mode
        if mode != "pd_ee_delta_pos":
            raise ValueError(f"DiscreteStepActions needs control_mode='pd_ee_delta_pos', the env uses {mode!r}")
        if not 0 < step_fraction <= 1:
            raise ValueError(f"step_fraction must lie in (0, 1], got {step_fraction}")
        self.steps = self.DIRECTIONS * np.float32(step_fraction)
        self.action_space = gym.spaces.Discrete(len(self.steps))

    def action(self, action):
        index = int(np.asarray(action).reshape(-1)[0])
        if not 0 <= index < len(self.steps):
            raise ValueError(f"discrete action {index} out of range 0..{len(self.steps) - 1}")
        return np.concatenate([self.steps[index], [1.0]]).astype(np.float32)


class BinaryJawActions(gym.ActionWrapper):
    """The jaw command as a switch: the policy's jaw action (the gripper's part of the action)
    closes the jaws fully below 0 and opens them fully from 0 up; the arm's part passes as it is.
    A deterministic actor trained on demos whose jaw commands are all -1 or +1 can settle on an
    average between them at the grasp site (-0.35 holds the jaws a third open, short of a grasp:
    results/REPORT.md, RlmanPickPlaceRail-v1); the switch turns any closing command into a full close."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        mapping = getattr(env.unwrapped.agent.controller, "action_mapping", {})
        if "gripper" not in mapping:
            raise ValueError(f"BinaryJawActions needs a controller with a gripper part; {env.unwrapped.control_mode} has {sorted(mapping)}")
        self.jaw = mapping["gripper"][0]

    def action(self, action):
        action = np.array(action, dtype=np.float32, copy=True)
        action[..., self.jaw] = np.where(action[..., self.jaw] < 0, -1.0, 1.0)
        return action


def discrete_expert_action(env) -> int:
    """The scripted reach expert on DiscreteStepActions: the step (or stay) that leaves the tool
    tip nearest the target. It walks the lattice to the lattice point nearest the target and
    stays there."""
    u = env.unwrapped
    offset = (u.goal_pos - u.agent.tcp_pos)[0].detach().cpu().numpy()
    steps = env.steps * u.step_size  # the 7 tool moves, metres
    return int(np.argmin(np.linalg.norm(offset[None] - steps, axis=1)))


class ProgressReward(gym.Wrapper):
    """A shaped reward for a learner that must tell one step from another: the distance
    (metres, info[distance_key]) gained this step in units of `step_length`, plus
    `success_bonus` while the task's success holds. A step straight at the goal earns about +1,
    one away about -1, staying 0: the gap between actions is the size of the reward itself,
    where under the task's dense reward, -||p - g|| / omega per step, it is a few per cent of the
    return (that is what an image DQN has to resolve). The sum over an episode telescopes to
    (d_0 - d_T) / step_length plus the bonus, so it still favours ending at the goal. Training
    only: success and the env's own reward (info["task_reward"]) are left as they are."""

    def __init__(self, env: gym.Env, step_length: float, distance_key: str = "tool_to_goal_dist",
                 success_bonus: float = 1.0):
        super().__init__(env)
        if not (np.isfinite(step_length) and step_length > 0):
            raise ValueError(f"step_length must be positive metres, got {step_length!r}")
        self.step_length, self.distance_key, self.success_bonus = float(step_length), distance_key, float(success_bonus)
        self._distance = None

    def _read(self, info: dict) -> float:
        if self.distance_key not in info:
            raise KeyError(f"ProgressReward needs info[{self.distance_key!r}]; the env's info has {sorted(info)}")
        return float(info[self.distance_key])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._distance = self._read(info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        distance = self._read(info)
        shaped = (self._distance - distance) / self.step_length + self.success_bonus * float(bool(info.get("success", False)))
        self._distance = distance
        return obs, shaped, terminated, truncated, {**info, "task_reward": reward}


class ToolToGoalInfo(gym.Wrapper):
    """Puts the tool-to-target offset over omega, (g - p) / omega, into info: as
    "tool_to_goal_scaled" for the state the step (or reset) returns, and as
    "obs_tool_to_goal_scaled" for the state the step's action was chosen in. "obs_aux_target" is
    the auxiliary target of dqn_image's aux_weight for that same state: the `parts` (AUX_PARTS) one after
    the other, so the read-out shares the Q-network's forward pass on the batch's observations
    (training only; the policy never sees it)."""

    _offset = None
    _aux = None

    def __init__(self, env: gym.Env, parts=("offset",)):
        super().__init__(env)
        unknown = [part for part in parts if part not in AUX_PARTS]
        if unknown or not parts:
            raise ValueError(f"unknown aux parts {unknown or list(parts)}: valid parts are {list(AUX_PARTS)}")
        # the regressed parts first, "pixels" last: DQNDemo.aux_loss splits the target there
        self.parts = tuple(part for part in AUX_PARTS if part in parts)
        self.grey = find_wrapper(env, EndoscopeGreyWrapper) if "pixels" in self.parts else None

    def _read(self):
        u = self.env.unwrapped
        tool, goal = u.agent.tcp_pos[0], u.goal_pos[0]
        values = dict(offset=(goal - tool) / u.workspace_half_size, tool=u.normalize_pos(tool), goal=u.normalize_pos(goal))
        if self.grey is not None:
            values["pixels"] = self.grey.frame_coords(torch.stack([goal, tool])[None])[0].flatten()
        as_np = lambda t: t.detach().cpu().numpy().astype(np.float32)
        return as_np(values["offset"]), as_np(torch.cat([values[part] for part in self.parts]))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._offset, self._aux = self._read()
        return obs, {**info, "tool_to_goal_scaled": self._offset}

    def step(self, action):
        if self._offset is None:
            raise RuntimeError("ToolToGoalInfo.step before reset")
        offset_before, aux_before = self._offset, self._aux
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._offset, self._aux = self._read()
        return obs, reward, terminated, truncated, {**info, "tool_to_goal_scaled": self._offset,
                                                    "obs_tool_to_goal_scaled": offset_before, "obs_aux_target": aux_before}
