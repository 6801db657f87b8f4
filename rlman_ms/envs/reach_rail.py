"""RlmanReachRail-v1: bring the tool tip onto one of the rail's grasp sites, tool perpendicular
to the table."""
from __future__ import annotations

from typing import Any

import torch

from mani_skill.utils.registration import register_env

from rlman_ms.envs.base import RlmanBaseEnv
from rlman_ms.envs.rail_base import RailTaskMixin

TILT_TOLERANCE_DEG = 10.0
"""The tool counts as perpendicular to the table when its axis (along the jaws) is within
10 degrees of vertical. The shaft itself pivots about the RCM, so only the distal tool can be."""


@register_env("RlmanReachRail-v1", max_episode_steps=100)
class RlmanReachRailEnv(RailTaskMixin, RlmanBaseEnv):
    """**Task:** put the tool tip (agent.tcp, between the jaw tips) on the episode's grasp site
    of the PAF rail, the tool perpendicular to the table (its axis within 10 deg of vertical).

    **Randomisations** (`randomization`, default `["grasp_site", "rail_pos"]`): `grasp_site`
    (one of 8), `rail_pos` (x, y in the volume), `rail_orientation` (old-code ranges, turned into
    the flat resting pose a rail dropped that way ends in: docs/randomisation.md), `tool_pos` (tool-tip start).

    **Success:** tip within `success_threshold` (3 mm) of the site and tool tilt <= 10 deg.

    **Rewards:** sparse 0 / -1; dense -||p - g|| / omega - tilt / 90 deg; normalized_dense =
    max(0, 1 - (||p - g|| / (4 omega) + tilt / 180 deg)).
    """

    TASK_VARIABLES = ("grasp_site", "rail_pos", "rail_orientation", "tool_pos")
    GOAL_OBS_KEYS = ("grasp_site_pos", "tcp_to_goal")
    DEFAULT_RANDOMIZATION = ("grasp_site", "rail_pos")

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self._load_rail()

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        self._place_rail(env_idx)

    @property
    def goal_pos(self) -> torch.Tensor:
        return self.grasp_site_pos

    def goal_conditions(self, info: dict) -> dict:
        return dict(tool_upright=info["tool_tilt_deg"] <= TILT_TOLERANCE_DEG)

    def evaluation_inputs(self) -> dict:
        return dict(site=self.grasp_site_pos, tcp=self.agent.tcp_pos, tool_tilt_deg=self.tool_tilt_deg,
                    rail_tilt_deg=self.rail.tilt_deg())

    def judge(self, state: dict) -> dict:
        site = state["site"]
        dist = torch.linalg.norm(site - state["tcp"], dim=1)
        tilt = state["tool_tilt_deg"]
        return dict(
            grasp_site_pos=site,
            success=(dist < self.success_threshold) & (tilt <= TILT_TOLERANCE_DEG),
            fail=torch.zeros_like(dist, dtype=torch.bool),
            tool_to_goal_dist=dist,
            tool_to_site_dist=dist,
            tool_tilt_deg=tilt,
            rail_tilt_deg=state["rail_tilt_deg"],
        )

    def _get_obs_extra(self, info: dict):
        obs = super()._get_obs_extra(info)
        if "state" in self.obs_mode:
            obs.update(self._rail_obs(info))
            obs.update(tcp_to_goal=(info["grasp_site_pos"] - self.agent.tcp_pos) / self.workspace_half_size)
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return -info["tool_to_goal_dist"] / self.workspace_half_size - info["tool_tilt_deg"] / 90.0

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        cost = info["tool_to_goal_dist"] / (4 * self.workspace_half_size) + info["tool_tilt_deg"] / 180.0
        return (1.0 - cost).clamp_min(0.0)
