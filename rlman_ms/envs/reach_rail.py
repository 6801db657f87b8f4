"""RlmanReachRail-v1: bring the tool tip onto one of the rail's grasp sites, tool perpendicular
to the table."""
from __future__ import annotations

from typing import Any

import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from rlman_ms import geometry as geo
from rlman_ms import randomization as rnd
from rlman_ms.envs.base import RlmanBaseEnv
from rlman_ms.objects.rail import PAFRail

FIXED_RAIL_XY = (0.015, -0.01)
FIXED_GRASP_SITE = 3
TILT_TOLERANCE_DEG = 10.0
"""The tool counts as perpendicular to the table when its axis (along the jaws) is within
10 degrees of vertical. The shaft itself pivots about the RCM, so only the distal tool can be."""


class RailTaskMixin:
    """The rail, its placement from the randomisation variables and its state terms; shared by
    every rail task."""

    def _load_rail(self):
        self.rail = PAFRail(self.scene, name="rail", initial_pose=sapien.Pose(p=[*FIXED_RAIL_XY, 0.0]))
        self.grasp_site_idx = torch.full((self.num_envs,), FIXED_GRASP_SITE, dtype=torch.long, device=self.device)

    def _place_rail(self, env_idx: torch.Tensor):
        u = self._episode_uniforms
        b = len(env_idx)
        with torch.device(self.device):
            if "rail_pos" in self.randomized:
                xy = self.sample_table_point(u["rail_pos"])
            else:
                xy = torch.tensor(FIXED_RAIL_XY).expand(b, 2)
            if "rail_orientation" in self.randomized:
                q = rnd.sample_rail_orientation(u["rail_orientation"])
                z = self.rail.rest_height(q)  # lifted clear of the table; it settles under physics
            else:
                q = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(b, 4)
                z = torch.full((b,), geo.TABLE_TOP_Z + 1e-4)
            self.rail.actor.set_pose(Pose.create_from_pq(torch.cat([xy, z[:, None]], dim=1), q))
            self.rail.actor.set_linear_velocity(torch.zeros(b, 3))
            self.rail.actor.set_angular_velocity(torch.zeros(b, 3))
            if "grasp_site" in self.randomized:
                site = (u["grasp_site"][:, 0] * geo.RAIL_NUM_SITES).long().clamp_max(geo.RAIL_NUM_SITES - 1)
            else:
                site = torch.full((b,), FIXED_GRASP_SITE, dtype=torch.long)
            self.grasp_site_idx[env_idx] = site

    @property
    def grasp_site_pos(self) -> torch.Tensor:
        """(B, 3) world position of this episode's grasp site."""
        return self.rail.grasp_site_position(self.grasp_site_idx)

    def _rail_obs(self, info: dict):
        pose = self.rail.pose
        return dict(
            rail_pos=self.normalize_pos(pose.p),
            rail_quat=pose.q,
            grasp_site_pos=self.normalize_pos(info["grasp_site_pos"]),
        )


@register_env("RlmanReachRail-v1", max_episode_steps=100)
class RlmanReachRailEnv(RailTaskMixin, RlmanBaseEnv):
    """**Task:** put the tool tip (agent.tcp, between the jaw tips) on the episode's grasp site
    of the PAF rail, the tool perpendicular to the table (its axis within 10 deg of vertical).

    **Randomisations** (`randomization`, default `["grasp_site", "rail_pos"]`): `grasp_site`
    (one of 8), `rail_pos` (x, y in the volume), `rail_orientation` (old-code ranges; the rail
    is lifted clear of the table and settles), `tool_pos` (tool-tip start).

    **Success:** tip within `success_threshold` (3 mm) of the site and tool tilt <= 10 deg.

    **Rewards:** sparse 0 / -1; dense -||p - g|| / omega - tilt / 90 deg; normalized_dense =
    max(0, 1 - (||p - g|| / (4 omega) + tilt / 180 deg)).
    """

    TASK_VARIABLES = ("grasp_site", "rail_pos", "rail_orientation", "tool_pos")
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

    def evaluate(self):
        site = self.grasp_site_pos
        dist = torch.linalg.norm(site - self.agent.tcp_pos, dim=1)
        tilt = self.tool_tilt_deg
        return dict(
            grasp_site_pos=site,
            success=(dist < self.success_threshold) & (tilt <= TILT_TOLERANCE_DEG),
            fail=torch.zeros_like(dist, dtype=torch.bool),
            tool_to_goal_dist=dist,
            tool_to_site_dist=dist,
            tool_tilt_deg=tilt,
            rail_tilt_deg=self.rail.tilt_deg(),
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
