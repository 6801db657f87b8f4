"""Observation wrappers, and the helper that finds the env under action wrappers."""
from __future__ import annotations

from typing import Sequence, Union

import cv2
import gymnasium as gym
import numpy as np
import torch


def below_action_wrappers(env: gym.Env) -> gym.Env:
    """The first wrapper under env's action wrappers (env itself if it is none): the one whose
    observations and goal methods an action wrapper on top passes through unchanged."""
    while isinstance(env, gym.ActionWrapper):
        env = env.env
    return env


class EndoscopeGreyWrapper(gym.ObservationWrapper):
    """The paper's image state: the endoscope's RGB frame as a 64 x 64 grey image (OpenCV).

    Wrap a ManiSkill env made with an obs mode that includes rgb (e.g. obs_mode="rgb").
    Observations become uint8 tensors of shape (num_envs, size, size, C), one grey channel per
    camera: `camera` names one camera or a sequence of them (None: every sensor camera of the
    env, in its order; the endoscope alone for every task's default cameras, endoscope and
    side for RlmanReachTarget-v1 with views="two_views"). With include_state=True a dict
    {"image": ..., "state": flat agent + task state} instead.
    """

    def __init__(self, env: gym.Env, size: int = 64, camera: Union[str, Sequence[str], None] = "endoscope",
                 include_state: bool = False):
        super().__init__(env)
        base = env.unwrapped
        if "rgb" not in base.obs_mode:
            raise ValueError(f"EndoscopeGreyWrapper needs an rgb obs mode, the env has obs_mode={base.obs_mode!r}")
        available = list(base._init_raw_obs["sensor_data"])
        cameras = available if camera is None else [camera] if isinstance(camera, str) else list(camera)
        missing = [c for c in cameras if c not in available]
        if missing or not cameras:
            raise KeyError(f"cameras {missing or cameras} not in the observation; cameras: {available}")
        self.size, self.cameras, self.include_state = int(size), tuple(cameras), include_state
        image_space = gym.spaces.Box(0, 255, (base.num_envs, self.size, self.size, len(self.cameras)), dtype=np.uint8)
        if include_state:
            state = self._state(base._init_raw_obs)
            state_space = gym.spaces.Box(-np.inf, np.inf, tuple(state.shape), dtype=np.float32)
            self.observation_space = gym.spaces.Dict(image=image_space, state=state_space)
        else:
            self.observation_space = image_space

    def _state(self, obs: dict) -> torch.Tensor:
        from mani_skill.utils import common

        parts = {k: obs[k] for k in ("agent", "extra") if k in obs}
        return common.flatten_state_dict(parts, use_torch=True)

    def grey(self, rgb: torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) uint8 -> (B, size, size, 1) uint8, grey via OpenCV, area resampling."""
        frames = rgb.cpu().numpy()
        out = np.empty((frames.shape[0], self.size, self.size, 1), dtype=np.uint8)
        for i, frame in enumerate(frames):
            grey = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
            out[i, :, :, 0] = cv2.resize(grey, (self.size, self.size), interpolation=cv2.INTER_AREA)
        return torch.from_numpy(out).to(rgb.device)

    def observation(self, obs):
        for camera in self.cameras:
            if camera not in obs["sensor_data"]:
                raise KeyError(f"camera {camera!r} not in the observation; cameras: {list(obs['sensor_data'])}")
        image = torch.cat([self.grey(obs["sensor_data"][c]["rgb"]) for c in self.cameras], dim=-1)
        if self.include_state:
            return dict(image=image, state=self._state(obs))
        return image

    def frame_coords(self, points: torch.Tensor) -> torch.Tensor:
        """Where world points (num_envs, N, 3), metres, appear in each camera's grey frame:
        (num_envs, cameras, N, 2) as (column, row) scaled to [-1, 1] across the frame (-1: left /
        top edge, 1: right / bottom edge), projected with the cameras' pinhole intrinsics and
        extrinsics (OpenCV convention). Points outside the view fall outside [-1, 1]."""
        sensors = self.env.unwrapped.scene.sensors
        coords = []
        for camera in self.cameras:
            params, config = sensors[camera].get_params(), sensors[camera].config
            extrinsic = params["extrinsic_cv"].to(points)  # world -> camera, (num_envs, 3, 4)
            in_camera = points @ extrinsic[:, :, :3].transpose(1, 2) + extrinsic[:, None, :, 3]
            pixels = in_camera @ params["intrinsic_cv"].to(points).transpose(1, 2)
            pixels = pixels[..., :2] / pixels[..., 2:]  # pixel units of the camera's own image
            size = torch.tensor([config.width, config.height], dtype=points.dtype, device=points.device)
            coords.append(pixels / size * 2.0 - 1.0)  # the grey resize keeps the frame's extent
        return torch.stack(coords, dim=1)


class ObstacleShieldWrapper(gym.Wrapper):
    """A safety layer for RlmanPickPlaceRailObstacles-v1 in pd_ee_delta_pos: every action passes
    through the task's shield_action(action, margin) before the step, which changes its tool
    motion as little as it can so that neither the tool nor a rail it holds or pushes comes within `margin`
    metres of an obstacle (the task's clearance model, batched over num_envs). The policy then
    learns and is tested in the shielded task: it is part of the controller, like a clip.
    info["shielded"] (num_envs,) says where the step's action was changed by more than
    rounding. With climb=True a push against an obstacle's side turns into a rise over it
    (shield_action's climb). Wrap the ManiSkill env itself (below observation and goal wrappers);
    a RecordEpisode under it records the actions the task executed, so its trajectories replay
    without the layer."""

    CHANGED = 1e-4  # action units (0.5 um of tool motion)

    def __init__(self, env: gym.Env, margin: float, climb: bool = False):
        super().__init__(env)
        base = env.unwrapped
        if not hasattr(base, "shield_action"):
            raise ValueError(f"ObstacleShieldWrapper needs a task with obstacles (RlmanPickPlaceRailObstacles-v1), "
                             f"not {base.spec.id if base.spec else type(base).__name__}")
        if base.control_mode != "pd_ee_delta_pos":
            raise ValueError(f"ObstacleShieldWrapper needs control_mode='pd_ee_delta_pos', the env uses {base.control_mode!r}")
        if not (np.isfinite(margin) and margin > 0):
            raise ValueError(f"shield margin must be positive metres, got {margin!r}")
        self.margin = float(margin)
        self.climb = bool(climb)

    def step(self, action):
        base = self.env.unwrapped
        checked = base._checked_action(action)  # the task's own errors: shape, NaN, type
        if isinstance(checked, dict):
            raise ValueError("ObstacleShieldWrapper takes plain actions, not a dict with a control_mode")
        batched = checked.reshape(base.num_envs, -1)
        safe = base.shield_action(batched, self.margin, climb=self.climb)
        shielded = (safe - batched.clamp(-1.0, 1.0)).abs().amax(dim=1) > self.CHANGED
        obs, reward, terminated, truncated, info = self.env.step(safe.reshape(checked.shape))
        info["shielded"] = shielded
        return obs, reward, terminated, truncated, info
