"""RlmanPickRail-v1: approach the episode's grasp site and grasp the rail there."""
from __future__ import annotations

from typing import Any

import torch

from mani_skill.utils.registration import register_env

from rlman_ms.envs.rail_base import GRASP_SENSOR_RANGE, RlmanRailGraspEnv, rail_off_table


@register_env("RlmanPickRail-v1", max_episode_steps=100)
class RlmanPickRailEnv(RlmanRailGraspEnv):
    """**Task:** grasp the PAF rail at the episode's grasp site (one of 8).

    **Randomisations** (`randomization`, default `["grasp_site", "rail_pos"]`): `grasp_site`,
    `rail_pos`, `rail_orientation`, `tool_pos`.

    **Grasp** (`grasp_mode`): "attach" (Static+, default) or "physical"; see rlman_ms.envs.rail_base.

    **Success:** the rail is grasped and the chosen site is within `success_threshold` (3 mm)
    of the jaw centre (agent.tcp, between the jaw tips). **Fail:** the rail left the table.

    **Rewards:** sparse 0 / -1. dense, staged (max 3): reach 1 - tanh(d_site / 2 cm), +1 while
    grasped with the chosen site between the jaws, 3 on success; normalized_dense = dense / 3.
    """

    TASK_VARIABLES = ("grasp_site", "rail_pos", "rail_orientation", "tool_pos")
    DEFAULT_RANDOMIZATION = ("grasp_site", "rail_pos")
    DENSE_REWARD_SCALE = 3.0
    GOAL_OBS_KEYS = ("grasp_site_pos", "tcp_to_site")

    @property
    def goal_pos(self) -> torch.Tensor:
        return self.grasp_site_pos

    def goal_conditions(self, info: dict) -> dict:
        return dict(grasped=info["is_grasped"])

    def evaluation_inputs(self) -> dict:
        return self.grasp_evaluation_inputs()

    def judge(self, state: dict) -> dict:
        site = state["site"]
        dist = torch.linalg.norm(site - state["tcp"], dim=1)
        grasped = state["grasped"]
        return dict(
            success=grasped & (dist < self.success_threshold),
            fail=rail_off_table(state["rail_pos"]),
            is_grasped=grasped,
            grasped_at_site=grasped & (dist < GRASP_SENSOR_RANGE),
            grasp_site_pos=site,
            tool_to_goal_dist=dist,
            tool_to_site_dist=dist,
            jaw_opening=state["jaw_opening"],
            rail_tilt_deg=state["rail_tilt_deg"],
            tool_tilt_deg=state["tool_tilt_deg"],
        )

    def _get_obs_extra(self, info: dict):
        obs = super()._get_obs_extra(info)
        obs["is_grasped"] = info["is_grasped"].float()[:, None]
        if "state" in self.obs_mode:
            obs.update(self._rail_obs(info))
            obs.update(tcp_to_site=(info["grasp_site_pos"] - self.agent.tcp_pos) / self.workspace_half_size)
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        reward = 1 - torch.tanh(info["tool_to_site_dist"] / 0.02)
        reward = reward + info["grasped_at_site"].float()
        return torch.where(info["success"], torch.full_like(reward, 3.0), reward)
