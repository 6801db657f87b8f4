"""RlmanPickPlaceRail-v1: pick the rail at the episode's grasp site and carry that site to a
target."""
from __future__ import annotations

from typing import Any

import torch

from mani_skill.utils.registration import register_env

from rlman_ms import geometry as geo
from rlman_ms.envs.rail_base import GRASP_SENSOR_RANGE, RlmanRailGraspEnv, rail_off_table

@register_env("RlmanPickPlaceRail-v1", max_episode_steps=100)
class RlmanPickPlaceRailEnv(RlmanRailGraspEnv):
    """**Task:** grasp the rail at the episode's grasp site and bring that site to the target
    (a 5 mm green sphere, visual only).

    **Randomisations** (`randomization`, default `["grasp_site", "rail_pos", "target"]`, the
    paper's E4): any of `grasp_site`, `rail_pos`, `rail_orientation`, `tool_pos`, `target`;
    presets E1..E6 are the paper's Table 2.

    **Success:** grasped at the chosen site (site within 4 mm of the jaw-tip point) and the site
    within `success_threshold` (3 mm) of the target. **Fail:** the rail left the table.

    **Rewards:** sparse 0 / -1. dense, staged (max 5): reach 1 - tanh(d_site / 2 cm), +1 grasped
    at the site, + 2 (1 - tanh(d_target / 5 cm)) while grasped, 5 on success; normalized = / 5.
    """

    TASK_VARIABLES = ("grasp_site", "rail_pos", "rail_orientation", "tool_pos", "target")
    DEFAULT_RANDOMIZATION = ("grasp_site", "rail_pos", "target")
    DENSE_REWARD_SCALE = 5.0
    GOAL_OBS_KEYS = ("goal_pos", "site_to_goal")

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self._load_target([0.1, 0.8, 0.2, 1], geo.FIXED_TARGET_POS)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        self._place_target(env_idx)

    @property
    def goal_pos(self) -> torch.Tensor:
        return self.step_cache.get("goal_pos", lambda: self.target.pose.p)

    def achieved_goal(self) -> torch.Tensor:
        return self.grasp_site_pos

    def goal_conditions(self, info: dict) -> dict:
        return dict(grasped_at_site=info["grasped_at_site"])

    def evaluation_inputs(self) -> dict:
        return dict(self.grasp_evaluation_inputs(), goal=self.goal_pos)

    def judge(self, state: dict) -> dict:
        site, goal, tcp = state["site"], state["goal"], state["tcp"]
        tool_to_site = torch.linalg.norm(site - tcp, dim=1)
        site_to_target = torch.linalg.norm(goal - site, dim=1)
        grasped = state["grasped"]
        at_site = grasped & (tool_to_site < GRASP_SENSOR_RANGE)
        return dict(
            success=at_site & (site_to_target < self.success_threshold),
            fail=rail_off_table(state["rail_pos"]),
            is_grasped=grasped,
            grasped_at_site=at_site,
            grasp_site_pos=site,
            tool_to_site_dist=tool_to_site,
            site_to_target_dist=site_to_target,
            tool_to_goal_dist=torch.linalg.norm(goal - tcp, dim=1),
            jaw_opening=state["jaw_opening"],
            rail_tilt_deg=state["rail_tilt_deg"],
            tool_tilt_deg=state["tool_tilt_deg"],
        )

    def _get_obs_extra(self, info: dict):
        obs = super()._get_obs_extra(info)
        obs["is_grasped"] = info["is_grasped"].float()[:, None]
        obs["goal_pos"] = self.normalize_pos(self.goal_pos)
        if "state" in self.obs_mode:
            obs.update(self._rail_obs(info))
            obs.update(
                tcp_to_site=(info["grasp_site_pos"] - self.agent.tcp_pos) / self.workspace_half_size,
                site_to_goal=(self.goal_pos - info["grasp_site_pos"]) / self.workspace_half_size,
            )
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        reward = 1 - torch.tanh(info["tool_to_site_dist"] / 0.02)
        at_site = info["grasped_at_site"].float()
        reward = reward + at_site + 2 * at_site * (1 - torch.tanh(info["site_to_target_dist"] / 0.05))
        return torch.where(info["success"], torch.full_like(reward, 5.0), reward)
