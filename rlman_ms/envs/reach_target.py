"""RlmanReachTarget-v1: bring the tool tip to a 5 mm target sphere (the paper's image reach)."""
from __future__ import annotations

from typing import Any

import torch

from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env

from rlman_ms import geometry as geo
from rlman_ms.envs.base import RlmanBaseEnv

@register_env("RlmanReachTarget-v1", max_episode_steps=100)
class RlmanReachTargetEnv(RlmanBaseEnv):
    """**Task:** move the PSM's tool tip (agent.tcp) to a 5 mm red sphere.

    **Randomisations** (`randomization`, default `["target"]`): `target` uniform in the volume's
    tool box; `tool_pos` the start of the tool tip in the same box (else p_home). Presets apply
    their `tool_pos`/`target` entries.

    **Success:** tool tip within `success_threshold` (3 mm) of the target centre.

    **Rewards:** sparse 0 / -1; dense -||p - g|| / omega (the paper's -k||p - g||, k = 1/omega),
    normalized_dense = max(0, 1 - ||p - g|| / (4 omega)).

    **Observations:** state: qpos, qvel, tcp position (normalised), tcp quaternion, jaw opening,
    goal and tool-to-goal (normalised). Image modes drop the goal terms: the target is seen by
    the `endoscope` camera.

    **Cameras** (`views`): `"endoscope"` (default) is the endoscope of every rlman task, placed
    to keep a whole rail in frame; in its frame a target a few millimetres nearer or farther
    along the view ray looks the same. `"two_views"` moves the endoscope in along the same line
    of sight until the target box fills its frame and adds a `side` camera (128 x 128) across
    the box along -x, which shows that depth (geometry.CLOSE_ENDOSCOPE_EYE, SIDE_CAMERA_*).
    """

    TASK_VARIABLES = ("tool_pos", "target")
    GOAL_OBS_KEYS = ("goal_pos", "tcp_to_goal")
    DEFAULT_RANDOMIZATION = ("target",)
    VIEWS = ("endoscope", "two_views")

    def __init__(self, *args, views: str = "endoscope", **kwargs):
        if views not in self.VIEWS:
            raise ValueError(f"unknown views {views!r}: valid views are {list(self.VIEWS)}")
        self.views = views
        super().__init__(*args, **kwargs)

    @property
    def _default_sensor_configs(self):
        if self.views == "endoscope":
            return super()._default_sensor_configs
        side = sapien_utils.look_at(eye=geo.SIDE_CAMERA_EYE, target=geo.SIDE_CAMERA_TARGET)
        return [
            self.endoscope_camera(geo.CLOSE_ENDOSCOPE_EYE, geo.CLOSE_ENDOSCOPE_TARGET),
            CameraConfig("side", side, geo.SIDE_CAMERA_SIZE, geo.SIDE_CAMERA_SIZE, geo.SIDE_CAMERA_FOVY,
                         geo.ENDOSCOPE_NEAR, geo.ENDOSCOPE_FAR),
        ]

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self._load_target([0.9, 0.1, 0.1, 1], geo.FIXED_TARGET_POS)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        self._place_target(env_idx)

    @property
    def goal_pos(self) -> torch.Tensor:
        return self.step_cache.get("goal_pos", lambda: self.target.pose.p)

    def evaluation_inputs(self) -> dict:
        return dict(goal=self.goal_pos, tcp=self.agent.tcp_pos)

    def judge(self, state: dict) -> dict:
        dist = torch.linalg.norm(state["goal"] - state["tcp"], dim=1)
        return dict(
            success=dist < self.success_threshold,
            fail=torch.zeros_like(dist, dtype=torch.bool),
            tool_to_goal_dist=dist,
        )

    def _get_obs_extra(self, info: dict):
        obs = super()._get_obs_extra(info)
        if "state" in self.obs_mode:
            obs.update(
                goal_pos=self.normalize_pos(self.goal_pos),
                tcp_to_goal=(self.goal_pos - self.agent.tcp_pos) / self.workspace_half_size,
            )
        return obs

    DENSE_REWARD_SCALE = 1.0

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return -info["tool_to_goal_dist"] / self.workspace_half_size

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return (1.0 - info["tool_to_goal_dist"] / (4 * self.workspace_half_size)).clamp_min(0.0)
