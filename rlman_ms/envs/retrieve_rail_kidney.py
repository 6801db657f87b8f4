"""RlmanRetrieveRailKidney-v1: pick the rail and place its suction base on a target site of a
kidney, parallel to the surface (the suction condition)."""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
import sapien
import torch

from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from rlman_ms import geometry as geo
from rlman_ms import randomization as rnd
from rlman_ms.assets import asset_dir
from rlman_ms.envs.rail_base import RlmanRailGraspEnv
from rlman_ms.utils.quat import quat_rotate, quat_z_axis

NORMAL_TOLERANCE_DEG = 10.0
"""Suction holds when the base normal is within 10 degrees of the surface normal."""
CONTACT_TOLERANCE = 0.003
"""The base counts as touching when its centre is within 3 mm of the surface along the normal."""
# Kidney pose randomisation of the old code: about x (pitch), y (roll, the long axis), z (yaw).
KIDNEY_PITCH = (math.radians(-20.0), math.radians(20.0))
KIDNEY_ROLL = (math.radians(-30.0), math.radians(30.0))
KIDNEY_YAW = (math.radians(-89.0), 0.0)
KIDNEY_SHIFT = 0.01


def _load_sites():
    data = json.loads((asset_dir() / "meshes" / "kidney_sites.json").read_text())
    return np.array(data["positions"]), np.array(data["normals"])


@register_env("RlmanRetrieveRailKidney-v1", max_episode_steps=200)
class RlmanRetrieveRailKidneyEnv(RlmanRailGraspEnv):
    """**Task:** pick the PAF rail (starting flat in front of the kidney, fixed) and place its
    base on the episode's target site on the kidney, base parallel to the surface.

    **Kidney:** a generated kidney-shaped mesh (assets/meshes/kidney.obj, 54 x 115 x 40 mm,
    triangle-mesh collision) with 5 target sites and their surface normals
    (assets/meshes/kidney_sites.json). Pose randomisation (`kidney_pose`): pitch [-20, 20),
    roll [-30, 30), yaw [-89, 0) degrees, position +- 1 cm in x and y; the kidney is lifted so
    it does not enter the table.

    **Randomisations** (default `["target", "kidney_pose"]`): `target` (which of the 5 sites),
    `kidney_pose`, `grasp_site` (one of the 4 central sites), `tool_pos`. Presets E1..E6: their `grasp_site`, `tool_pos`
    and `target` entries; a preset's `target` also randomises `kidney_pose`.

    **Success:** base centre within 3 mm of the site, base normal within 10 deg of the surface
    normal, base touching the surface (within 3 mm along the normal). **Fail:** the rail left
    the table.

    **Control:** default `pd_ee_delta_pose` (the rail must be turned to the surface). In
    `pd_ee_delta_pos` the tool keeps its starting orientation, so only sites whose normal is
    within 10 deg of the rail's as-grasped orientation can be satisfied.

    **Rewards:** sparse 0 / -1; dense, staged (max 6): reach, grasp, carry the base to the site,
    align the normal, 6 on success; normalized_dense = dense / 6.
    """

    TASK_VARIABLES = ("grasp_site", "tool_pos", "target", "kidney_pose")
    GRASP_SITE_RANGE = (2, 6)
    """A randomised grasp site is one of the 4 central ones: grasped at an end site (25-35 mm
    from the base centre) the rail cannot be laid on a tilted kidney within the wrist's limits."""
    DEFAULT_RANDOMIZATION = ("target", "kidney_pose")
    DENSE_REWARD_SCALE = 6.0
    # target_normal stays in the observation: the base_parallel condition is judged against it.
    GOAL_OBS_KEYS = ("target_pos", "base_to_target")

    def __init__(self, *args, randomization=None, control_mode: str = "pd_ee_delta_pose", **kwargs):
        if isinstance(randomization, str) and randomization in rnd.PRESETS and "target" in rnd.PRESETS[randomization]:
            randomization = [v for v in rnd.PRESETS[randomization] if v in self.TASK_VARIABLES] + ["kidney_pose"]
        super().__init__(*args, randomization=randomization, control_mode=control_mode, **kwargs)

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        mesh_path = str(asset_dir() / "meshes" / "kidney.obj")
        builder = self.scene.create_actor_builder()
        builder.add_nonconvex_collision_from_file(mesh_path)
        builder.add_visual_from_file(mesh_path, material=sapien.render.RenderMaterial(base_color=[0.55, 0.16, 0.14, 1.0]))
        builder.initial_pose = sapien.Pose(p=geo.KIDNEY_POS)
        self.kidney = builder.build_kinematic(name="kidney")
        import trimesh

        hull = trimesh.load(mesh_path, force="mesh").convex_hull.vertices
        dev = self.device
        self._kidney_hull = torch.tensor(hull, dtype=torch.float32, device=dev)
        sites, normals = _load_sites()
        self._site_local = torch.tensor(sites, dtype=torch.float32, device=dev)
        self._normal_local = torch.tensor(normals, dtype=torch.float32, device=dev)
        self.target_idx = torch.zeros(self.num_envs, dtype=torch.long, device=dev)
        self.kidney_top = torch.full((self.num_envs,), float(geo.KIDNEY_SIZE[2]), device=dev)

    def _draw_uniforms(self, env_idx):
        u = super()._draw_uniforms(env_idx)
        extra = self._batched_episode_rng[env_idx].uniform(size=5)
        u["kidney_pose"] = torch.as_tensor(np.asarray(extra).reshape(len(env_idx), 5), dtype=torch.float32, device=self.device)
        return u

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        b = len(env_idx)
        dev = self.device
        u = self._episode_uniforms
        if "kidney_pose" in self.randomized:
            k = u["kidney_pose"]
            lo = torch.tensor([KIDNEY_PITCH[0], KIDNEY_ROLL[0], KIDNEY_YAW[0]], device=dev)
            hi = torch.tensor([KIDNEY_PITCH[1], KIDNEY_ROLL[1], KIDNEY_YAW[1]], device=dev)
            q = rnd.euler_xyz_to_quat(lo + (hi - lo) * k[:, :3])
            xy = torch.as_tensor(geo.KIDNEY_POS[:2], dtype=torch.float32, device=dev) + (2 * k[:, 3:5] - 1) * KIDNEY_SHIFT
        else:
            q = torch.tensor([1.0, 0.0, 0.0, 0.0], device=dev).expand(b, 4)
            xy = torch.as_tensor(geo.KIDNEY_POS[:2], dtype=torch.float32, device=dev).expand(b, 2)
        hull = quat_rotate(q[:, None], self._kidney_hull[None].expand(b, -1, -1))
        z = geo.TABLE_TOP_Z - hull[..., 2].min(dim=1).values
        self.kidney.set_pose(Pose.create_from_pq(torch.cat([xy, z[:, None]], dim=1), q))
        self.kidney_top[env_idx] = z + hull[..., 2].max(dim=1).values
        if "target" in self.randomized:
            site = (u["target"][:, 0] * len(self._site_local)).long().clamp_max(len(self._site_local) - 1)
        else:
            site = torch.zeros(b, dtype=torch.long, device=dev)
        self.target_idx[env_idx] = site

    def _rail_start_pose(self, env_idx: torch.Tensor) -> Pose:
        start = torch.tensor(geo.KIDNEY_RAIL_START, device=self.device)
        b = len(env_idx)
        return Pose.create_from_pq(start[:3].expand(b, 3), start[3:].expand(b, 4))

    # ------------------------------------------------------------------ task
    @property
    def target_site(self) -> tuple[torch.Tensor, torch.Tensor]:
        """World position (B, 3) and outward surface normal (B, 3) of the episode's target site."""
        pose = self.kidney.pose
        p = pose.p + quat_rotate(pose.q, self._site_local[self.target_idx])
        n = quat_rotate(pose.q, self._normal_local[self.target_idx])
        return p, n

    @property
    def goal_pos(self) -> torch.Tensor:
        return self.target_site[0]

    def achieved_goal(self) -> torch.Tensor:
        return self.rail.pose.p  # the centre of the rail's suction base

    def goal_conditions(self, info: dict) -> dict:
        return dict(base_parallel=info["base_normal_error_deg"] <= NORMAL_TOLERANCE_DEG,
                    base_on_surface=info["base_height_above_surface"].abs() <= CONTACT_TOLERANCE)

    def evaluate(self):
        site_p, site_n = self.target_site
        rail = self.rail.pose
        base = rail.p  # the rail frame's origin is the centre of its suction face
        base_up = quat_z_axis(rail.q)  # the base faces -z: parallel to the surface when up = n
        base_to_site = torch.linalg.norm(site_p - base, dim=1)
        normal_err = torch.rad2deg(torch.arccos((base_up * site_n).sum(-1).clamp(-1.0, 1.0)))
        height = ((base - site_p) * site_n).sum(-1)
        grasp_site = self.grasp_site_pos
        tool_to_site = torch.linalg.norm(grasp_site - self.agent.tcp_pos, dim=1)
        grasped = self.is_grasped()
        success = (base_to_site < self.success_threshold) & (normal_err <= NORMAL_TOLERANCE_DEG) & (height.abs() <= CONTACT_TOLERANCE)
        return dict(
            success=success,
            fail=self._rail_off_table(),
            is_grasped=grasped,
            grasped_at_site=grasped & (tool_to_site < 0.004),
            grasp_site_pos=grasp_site,
            tool_to_site_dist=tool_to_site,
            base_to_target_dist=base_to_site,
            base_normal_error_deg=normal_err,
            base_height_above_surface=height,
            rail_tilt_deg=self.rail.tilt_deg(),
            tool_tilt_deg=self.tool_tilt_deg,
        )

    def _get_obs_extra(self, info: dict):
        obs = super()._get_obs_extra(info)
        site_p, site_n = self.target_site
        obs["is_grasped"] = info["is_grasped"].float()[:, None]
        obs["target_pos"] = self.normalize_pos(site_p)
        obs["target_normal"] = site_n
        if "state" in self.obs_mode:
            obs.update(self._rail_obs(info))
            obs.update(
                kidney_pos=self.normalize_pos(self.kidney.pose.p),
                kidney_quat=self.kidney.pose.q,
                base_to_target=(site_p - self.rail.pose.p) / self.workspace_half_size,
                tcp_to_site=(info["grasp_site_pos"] - self.agent.tcp_pos) / self.workspace_half_size,
            )
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        reward = 1 - torch.tanh(info["tool_to_site_dist"] / 0.02)
        held = info["grasped_at_site"].float()
        reward = reward + held
        reward = reward + 2 * held * (1 - torch.tanh(info["base_to_target_dist"] / 0.05))
        reward = reward + held * (1 - info["base_normal_error_deg"] / 180.0)
        return torch.where(info["success"], torch.full_like(reward, 6.0), reward)

    def _get_task_state(self) -> dict:
        state = super()._get_task_state()
        state.update(target_site=self.target_idx.float()[:, None], kidney_top=self.kidney_top[:, None])
        return state

    def _set_task_state(self, task: dict, env_idx) -> None:
        super()._set_task_state(task, env_idx)
        if "target_site" in task:
            self.target_idx[env_idx] = task["target_site"].reshape(-1).round().long().to(self.device)
            self.kidney_top[env_idx] = task["kidney_top"].reshape(-1).to(self.kidney_top)
