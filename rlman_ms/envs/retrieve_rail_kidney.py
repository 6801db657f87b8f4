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
from rlman_ms.envs.rail_base import GRASP_SENSOR_RANGE, RlmanRailGraspEnv, rail_off_table
from rlman_ms.robot import kinematics as kin
from rlman_ms.utils.quat import angle_between_deg, quat_conj, quat_rotate, quat_to_matrix, quat_z_axis

NORMAL_TOLERANCE_DEG = 10.0
"""Suction holds when the base normal is within 10 degrees of the surface normal."""
CONTACT_TOLERANCE = 0.003
"""The base counts as touching when its centre is within 3 mm of the surface along the normal."""
# Kidney pose randomisation of the old code: about x (pitch), y (roll, the long axis), z (yaw).
KIDNEY_PITCH = (math.radians(-20.0), math.radians(20.0))
KIDNEY_ROLL = (math.radians(-30.0), math.radians(30.0))
KIDNEY_YAW = (math.radians(-89.0), 0.0)
KIDNEY_SHIFT = 0.01
KIDNEY_POSE_CANDIDATES = 8
"""Kidney poses drawn per episode (batched); the first whose target site is in reach is used."""
PLACE_APPROACH = 0.015
"""A target site is in reach when the base can be held on it and this far out along its
normal (the approach the expert comes down)."""
REACH_MARGIN = 0.02
"""Joint-limit margin of that check, rad: the grasp is not exact."""
PLACEMENT_YAWS = 16
"""Turns of the rail about the surface normal tried for the placement (22.5 deg apart)."""
TOOL_START_CANDIDATES = 16
"""Tool starts drawn per episode (batched); the first one clear of the kidney is used."""
TOOL_START_CLEARANCE = 0.005
"""A tool start keeps its jaws and shaft this far outside the kidney's convex hull."""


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
    it does not enter the table. Of 8 pose draws the first whose target site is in reach is
    used: the tool can hold the rail in `placement_rotation` with its base on the site and 15 mm
    out along the normal, every rotary joint 0.02 rad inside its limits. Some tilted poses put a
    site (mostly the far-end one, tilted away from the RCM) where the outer pitch or the wrist
    cannot lay the base flat on it: unsolvable, so not sampled.

    **Randomisations** (default `["target", "kidney_pose"]`): `target` (which of the 5 sites),
    `kidney_pose`, `grasp_site` (one of the 4 central sites), `tool_pos`. Presets E1..E6: their `grasp_site`, `tool_pos`
    and `target` entries; a preset's `target` also randomises `kidney_pose`. A random tool start
    keeps the tool (jaws and shaft up to the RCM) 5 mm outside the kidney's convex hull: of 16
    draws in the volume, the first clear one is used (a start inside or touching the kidney
    jams the tool against the triangle mesh).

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
    # target_normal is the desired goal direction: left out of the goal observation too.
    GOAL_OBS_KEYS = ("target_pos", "target_normal", "base_to_target")
    GOAL_DIRECTION_TOLERANCE_DEG = NORMAL_TOLERANCE_DEG
    # Carrying the rail over the kidney takes the tcp up to 29 mm below the RCM. In pose control
    # the shaft can follow the tilt: random steps this close moved the tip at most 1.7 step
    # lengths (docs/benchmarks.md; the position-only tasks keep the 40 mm default).
    MIN_TCP_DEPTH = 0.025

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

        hull = trimesh.load(mesh_path, force="mesh").convex_hull
        dev = self.device
        self._kidney_hull = torch.tensor(hull.vertices, dtype=torch.float32, device=dev)
        # the hull's face planes n . x = d (kidney frame): the signed distance is their maximum
        self._hull_normals = torch.tensor(hull.face_normals, dtype=torch.float32, device=dev)
        self._hull_offsets = (self._hull_normals * torch.tensor(hull.vertices[hull.faces[:, 0]], dtype=torch.float32, device=dev)).sum(-1)
        sites, normals = _load_sites()
        self._site_local = torch.tensor(sites, dtype=torch.float32, device=dev)
        self._normal_local = torch.tensor(normals, dtype=torch.float32, device=dev)
        self.target_idx = torch.zeros(self.num_envs, dtype=torch.long, device=dev)
        self.kidney_top = torch.full((self.num_envs,), float(geo.KIDNEY_SIZE[2]), device=dev)
        start = torch.tensor(geo.KIDNEY_RAIL_START, device=dev)
        self._rail_start_rot = quat_to_matrix(start[None, 3:])[0]
        self._home_tool_rot = kin.tcp_pose_matrix(self._home_qpos[None, :6].double())[0, :3, :3].float()
        self._shaft_samples = torch.arange(0.0, 0.1, 0.004, device=dev)  # the shaft up to 10 cm above the wrist

    def _draw_uniforms(self, env_idx):
        u = super()._draw_uniforms(env_idx)
        b, n_pose = len(env_idx), 5 * KIDNEY_POSE_CANDIDATES
        n = n_pose + (TOOL_START_CANDIDATES - 1) * 4
        extra = self._batched_episode_rng[env_idx].uniform(size=n)
        extra = torch.as_tensor(np.asarray(extra).reshape(b, n), dtype=torch.float32, device=self.device)
        u["kidney_pose"] = extra[:, :n_pose].reshape(b, KIDNEY_POSE_CANDIDATES, 5)
        u["tool_pos_candidates"] = extra[:, n_pose:].reshape(b, TOOL_START_CANDIDATES - 1, 4)
        return u

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        b = len(env_idx)
        dev = self.device
        u = self._episode_uniforms
        if "target" in self.randomized:
            site = (u["target"][:, 0] * len(self._site_local)).long().clamp_max(len(self._site_local) - 1)
        else:
            site = torch.zeros(b, dtype=torch.long, device=dev)
        self.target_idx[env_idx] = site
        if "kidney_pose" in self.randomized:
            draws = u["kidney_pose"]  # (b, C, 5)
            c = draws.shape[1]
            p, q, top = self._kidney_pose(draws.reshape(b * c, 5))
            ok = self._placement_in_reach(p, q, site.repeat_interleave(c), self.grasp_site_idx[env_idx].repeat_interleave(c))
            first = torch.argmax(ok.reshape(b, c).int(), dim=1) + torch.arange(b, device=dev) * c
            p, q, top = p[first], q[first], top[first]
        else:
            p, q, top = self._kidney_pose(None, b)
        self.kidney.set_pose(Pose.create_from_pq(p, q))
        self.kidney_top[env_idx] = top
        if "tool_pos" in self.randomized:
            draws = torch.cat([u["tool_pos"][:, None], u["tool_pos_candidates"]], dim=1)  # (b, C, 4)
            self.set_tool_start(env_idx, self.tool_start_clear_of_kidney(p, q, draws))

    def _kidney_pose(self, draws: torch.Tensor | None, b: int = 0):
        """Kidney position (N, 3), orientation (N, 4) and top height (N,) from uniforms (N, 5),
        or the nominal pose (b of them) for None; lifted so that it rests on the table."""
        dev = self.device
        if draws is not None:
            lo = torch.tensor([KIDNEY_PITCH[0], KIDNEY_ROLL[0], KIDNEY_YAW[0]], device=dev)
            hi = torch.tensor([KIDNEY_PITCH[1], KIDNEY_ROLL[1], KIDNEY_YAW[1]], device=dev)
            q = rnd.euler_xyz_to_quat(lo + (hi - lo) * draws[:, :3])
            xy = torch.as_tensor(geo.KIDNEY_POS[:2], dtype=torch.float32, device=dev) + (2 * draws[:, 3:5] - 1) * KIDNEY_SHIFT
        else:
            q = torch.tensor([1.0, 0.0, 0.0, 0.0], device=dev).expand(b, 4)
            xy = torch.as_tensor(geo.KIDNEY_POS[:2], dtype=torch.float32, device=dev).expand(b, 2)
        hull = quat_rotate(q[:, None], self._kidney_hull[None].expand(len(q), -1, -1))
        z = geo.TABLE_TOP_Z - hull[..., 2].min(dim=1).values
        return torch.cat([xy, z[:, None]], dim=1), q, z + hull[..., 2].max(dim=1).values

    def placement_rotation(self, site_p: torch.Tensor, normal: torch.Tensor, grasp_idx: torch.Tensor):
        """The rail's orientation (N, 3, 3) for placing its base on a site, and the tool's joint
        margin there (N,): up axis on the surface normal, turned about it to the one of
        PLACEMENT_YAWS that keeps the tool farthest inside its joint limits, holding the rail at
        grasp_idx as grasped at its start (tool pointing down), with the base on the site and
        PLACE_APPROACH out along the normal. The margin is the smallest distance of a rotary
        joint to a limit (rad; negative past one, -inf with the insertion out of range)."""
        n_pts, dev = len(site_p), site_p.device
        # in-plane reference direction: towards the RCM (any vector not along the normal)
        to_rcm = torch.as_tensor(geo.RCM_POS, dtype=site_p.dtype, device=dev) - site_p
        ref = to_rcm - (to_rcm * normal).sum(-1, keepdim=True) * normal
        ref = ref / torch.linalg.norm(ref, dim=-1, keepdim=True).clamp_min(1e-9)
        yaw = torch.arange(PLACEMENT_YAWS, device=dev) * (2 * math.pi / PLACEMENT_YAWS)
        y = torch.cos(yaw)[None, :, None] * ref[:, None] + torch.sin(yaw)[None, :, None] * torch.linalg.cross(normal, ref, dim=-1)[:, None]
        n = normal[:, None].expand_as(y)
        rot = torch.stack([torch.linalg.cross(y, n, dim=-1), y, n], dim=-1)  # (N, K, 3, 3)
        tool_rot = (rot @ self._rail_start_rot.T @ self._home_tool_rot).double().reshape(-1, 3, 3)
        grasp = (rot @ self.rail.site_offsets[grasp_idx][:, None, :, None])[..., 0]
        rcm = torch.as_tensor(geo.RCM_POS, dtype=torch.float64, device=dev)
        home = self._home_qpos[None, :6].double().expand(len(tool_rot), 6)
        lower = torch.as_tensor(kin.ARM_LOWER, device=dev)
        upper = torch.as_tensor(kin.ARM_UPPER, device=dev)
        rotary = torch.tensor([0, 1, 3, 4, 5], device=dev)
        margin = torch.full((n_pts, PLACEMENT_YAWS), math.inf, dtype=torch.float64, device=dev)
        for out in (0.0, PLACE_APPROACH):
            tcp = (site_p[:, None] + normal[:, None] * out + grasp).double().reshape(-1, 3) - rcm
            q = kin.inverse_kinematics(tcp, tool_rot, q_reference=home, clip_to_limits=False)
            m = torch.minimum(q - lower, upper - q)
            m_rot = m[:, rotary].min(dim=1).values.masked_fill(m[:, 2] < 0, -math.inf)
            margin = torch.minimum(margin, m_rot.reshape(n_pts, PLACEMENT_YAWS))
        best_margin, best = margin.max(dim=1)
        return rot[torch.arange(n_pts, device=dev), best], best_margin.float()

    @property
    def placement_rail_rotation(self) -> torch.Tensor:
        """(B, 3, 3) placement_rotation for this episode's target site and grasp site."""
        site_p, site_n = self.target_site
        return self.placement_rotation(site_p, site_n, self.grasp_site_idx)[0]

    def _placement_in_reach(self, kidney_p, kidney_q, target_idx, grasp_idx) -> torch.Tensor:
        """(N,) whether a kidney pose puts the target site within reach: placement_rotation's
        joint margin is at least REACH_MARGIN."""
        site_p = kidney_p + quat_rotate(kidney_q, self._site_local[target_idx])
        normal = quat_rotate(kidney_q, self._normal_local[target_idx])
        return self.placement_rotation(site_p, normal, grasp_idx)[1] >= REACH_MARGIN

    def tool_start_clear_of_kidney(self, kidney_p: torch.Tensor, kidney_q: torch.Tensor, draws: torch.Tensor) -> torch.Tensor:
        """(B, 3) the first of the tool-start draws (B, C, 4 uniforms) whose tool, pointing down,
        stays TOOL_START_CLEARANCE outside the kidney's hull (the first draw if none does)."""
        b, c = draws.shape[:2]
        tcp = self.sample_tool_start(draws.reshape(b * c, 4)).reshape(b, c, 3)
        wrist = tcp.clone()
        wrist[..., 2] += kin.TOOL_TIP_LENGTH + kin.PSM_DH[5].a  # pointing down
        rcm = torch.as_tensor(geo.RCM_POS, dtype=tcp.dtype, device=tcp.device)
        pts, radii = kin.tool_capsule_points(tcp, wrist, self._shaft_samples, rcm)  # (B, C, N, 3)
        pts = pts.reshape(b, -1, 3)
        local = quat_rotate(quat_conj(kidney_q)[:, None], pts - kidney_p[:, None])
        dist = (local @ self._hull_normals.T - self._hull_offsets).max(dim=-1).values.reshape(b, c, -1)
        clear = (dist > radii + TOOL_START_CLEARANCE).all(dim=-1)
        first = torch.argmax(clear.int(), dim=1)
        return tcp[torch.arange(b, device=tcp.device), first]

    def _rail_start_pose(self, env_idx: torch.Tensor) -> Pose:
        start = torch.tensor(geo.KIDNEY_RAIL_START, device=self.device)
        b = len(env_idx)
        return Pose.create_from_pq(start[:3].expand(b, 3), start[3:].expand(b, 4))

    # ------------------------------------------------------------------ task
    @property
    def target_site(self) -> tuple[torch.Tensor, torch.Tensor]:
        """World position (B, 3) and outward surface normal (B, 3) of the episode's target site."""
        return self.step_cache.get("target_site", self._target_site)

    def _target_site(self) -> tuple[torch.Tensor, torch.Tensor]:
        pose = self.kidney.pose
        p = pose.p + quat_rotate(pose.q, self._site_local[self.target_idx])
        n = quat_rotate(pose.q, self._normal_local[self.target_idx])
        return p, n

    @property
    def goal_pos(self) -> torch.Tensor:
        return self.target_site[0]

    def achieved_goal(self) -> torch.Tensor:
        return self.rail.pose.p  # the centre of the rail's suction base

    @property
    def base_normal(self) -> torch.Tensor:
        """(B, 3) the rail's base normal: the base faces -z, so it is parallel to the surface
        when this equals the surface normal."""
        return quat_z_axis(self.rail.pose.q)

    def goal_direction(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.base_normal, self.target_site[1]

    def goal_conditions(self, info: dict) -> dict:
        # base parallel to the surface is the goal direction (goal_direction), not a flag
        return dict(base_on_surface=info["base_height_above_surface"].abs() <= CONTACT_TOLERANCE)

    def evaluation_inputs(self) -> dict:
        site_p, site_n = self.target_site  # once per step: goal_pos and goal_direction derive from it
        # the rail frame's origin is the centre of its suction face
        return dict(self.grasp_evaluation_inputs(), target_p=site_p, target_n=site_n, base_normal=self.base_normal)

    def judge(self, state: dict) -> dict:
        site_p, site_n, base = state["target_p"], state["target_n"], state["rail_pos"]
        base_to_site = torch.linalg.norm(site_p - base, dim=1)
        normal_err = angle_between_deg(state["base_normal"], site_n)
        height = ((base - site_p) * site_n).sum(-1)
        grasp_site = state["site"]
        tool_to_site = torch.linalg.norm(grasp_site - state["tcp"], dim=1)
        grasped = state["grasped"]
        success = (base_to_site < self.success_threshold) & (normal_err <= NORMAL_TOLERANCE_DEG) & (height.abs() <= CONTACT_TOLERANCE)
        return dict(
            success=success,
            fail=rail_off_table(base),
            is_grasped=grasped,
            grasped_at_site=grasped & (tool_to_site < GRASP_SENSOR_RANGE),
            grasp_site_pos=grasp_site,
            tool_to_site_dist=tool_to_site,
            base_to_target_dist=base_to_site,
            base_normal_error_deg=normal_err,
            base_height_above_surface=height,
            rail_tilt_deg=state["rail_tilt_deg"],
            tool_tilt_deg=state["tool_tilt_deg"],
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
