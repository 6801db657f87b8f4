"""What the rail tasks share: the rail and its placement from the randomisation variables,
the grasp site of the episode, and the two grasp modes.

Grasp modes (`grasp_mode`):
- "attach", the paper's Static+: the rail is grasped when the commanded jaw opening is below
  0.25 of full and the proximity check between the jaws sees the rail (a grasp site within
  4 mm of the point between the jaw tips). While grasped it keeps its pose relative to the
  jaws (re-imposed before every physics substep, with the jaws' velocity); opening past the
  threshold releases it, and it falls and settles under physics.
- "physical": no attachment; the rail is held only by the jaws' contact and friction, and
  counts as grasped while both jaws press on it.
"""
from __future__ import annotations

import sapien
import torch

from mani_skill.utils.structs.pose import Pose

from rlman_ms import geometry as geo
from rlman_ms import randomization as rnd
from rlman_ms.envs.base import RlmanBaseEnv
from rlman_ms.objects.rail import PAFRail
from rlman_ms.utils.quat import quat_conj, quat_mul, quat_rotate

GRASP_MODES = ("attach", "physical")
GRASP_JAW_THRESHOLD = 0.25
"""Static+ closes below this commanded opening (paper; the old code used 0.3)."""
GRASP_SENSOR_RANGE = 0.004
"""The proximity sensor between the jaws sees a grasp site within 4 mm of the jaw-tip point."""
CONTACT_FORCE_THRESHOLD = 1e-3
"""Newtons of jaw-on-rail force that count as touching (physical mode)."""
FIXED_RAIL_XY = (0.015, -0.01)
RAIL_DROP = 0.0015
"""A flat rail starts this far above the table and settles in the first steps: beyond the
1 mm contact offset, so PhysX keeps no contact cache from the previous episode and the same
seed gives exactly the same episode."""
FIXED_GRASP_SITE = 3


class RailTaskMixin:
    """The rail, its placement and its state terms."""

    GRASP_SITE_RANGE = (0, geo.RAIL_NUM_SITES)
    """Sites [lo, hi) a randomised grasp site is drawn from."""

    def _load_rail(self):
        self.rail = PAFRail(self.scene, name="rail", initial_pose=sapien.Pose(p=[*FIXED_RAIL_XY, 0.0]))
        self.grasp_site_idx = torch.full((self.num_envs,), FIXED_GRASP_SITE, dtype=torch.long, device=self.device)

    def _place_rail(self, env_idx: torch.Tensor, fixed_pose: Pose | None = None):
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
                z = torch.full((b,), geo.TABLE_TOP_Z + RAIL_DROP)
            pose = Pose.create_from_pq(torch.cat([xy, z[:, None]], dim=1), q) if fixed_pose is None else fixed_pose
            self.rail.actor.set_pose(pose)
            self.rail.actor.set_linear_velocity(torch.zeros(b, 3))
            self.rail.actor.set_angular_velocity(torch.zeros(b, 3))
            if "grasp_site" in self.randomized:
                lo, hi = self.GRASP_SITE_RANGE
                site = lo + (u["grasp_site"][:, 0] * (hi - lo)).long().clamp_max(hi - lo - 1)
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

    def is_grasped(self) -> torch.Tensor:
        """(B,) whether the rail is grasped; tasks without grasping never grasp it."""
        return torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)

    def _get_task_state(self) -> dict:
        state = super()._get_task_state()
        state["grasp_site"] = self.grasp_site_idx.float()[:, None]
        return state

    def _set_task_state(self, task: dict, env_idx) -> None:
        super()._set_task_state(task, env_idx)
        if "grasp_site" in task:
            self.grasp_site_idx[env_idx] = task["grasp_site"].reshape(-1).round().long().to(self.device)

    def _rail_off_table(self) -> torch.Tensor:
        """The rail fell off the table (pushed out of the scene)."""
        return self.rail.pose.p[:, 2] < geo.TABLE_TOP_Z - 0.02


class RlmanRailGraspEnv(RailTaskMixin, RlmanBaseEnv):
    """Base of the tasks that grasp the rail. Adds the `grasp_mode` option."""

    def __init__(self, *args, grasp_mode: str = "attach", **kwargs):
        if grasp_mode not in GRASP_MODES:
            raise ValueError(f"unknown grasp_mode {grasp_mode!r}: valid modes are {list(GRASP_MODES)}")
        self.grasp_mode = grasp_mode
        super().__init__(*args, **kwargs)

    @property
    def _default_sim_config(self):
        config = super()._default_sim_config
        if self.grasp_mode == "physical":
            # A friction grasp of a 6 g rail on a 3.2 mm post needs the jaw drives and contacts
            # solved to convergence: at 20 iterations the squeeze reaches a third of the jaws'
            # 0.16 N m and the rail swings out; 60 / 10 hold it within 1 mm and 2 deg.
            config.scene_config.solver_position_iterations = 60
            config.scene_config.solver_velocity_iterations = 10
        return config

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self._load_rail()
        b = self.num_envs
        self._attached = torch.zeros(b, dtype=torch.bool, device=self.device)
        self._rel_p = torch.zeros(b, 3, device=self.device)
        self._rel_q = torch.zeros(b, 4, device=self.device)
        self._rel_q[:, 0] = 1.0

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        self._attached[env_idx] = False
        self._place_rail(env_idx, fixed_pose=self._rail_start_pose(env_idx))

    def _rail_start_pose(self, env_idx: torch.Tensor) -> Pose | None:
        """A fixed start pose for the rail, or None to place it from the randomisation."""
        return None

    # ------------------------------------------------------------------ grasping
    def nearest_site(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Distance (B,) from the jaw-tip point to the nearest grasp site, and its index (B,)."""
        d = torch.linalg.norm(self.rail.grasp_site_positions() - self.agent.tcp_pos[:, None, :], dim=-1)
        return d.min(dim=1)

    def _jaw_contacts(self) -> torch.Tensor:
        """(B, 2) jaw-on-rail contact force magnitudes, newtons."""
        forces = [self.scene.get_pairwise_contact_forces(link, self.rail.actor) for link in self.agent.jaw_links]
        return torch.stack([torch.linalg.norm(f, dim=-1) for f in forces], dim=1)

    def _update_attachment(self):
        closed = self.agent.jaw_command < GRASP_JAW_THRESHOLD
        dist, _ = self.nearest_site()
        start = closed & ~self._attached & (dist < GRASP_SENSOR_RANGE)
        tcp, rail = self.agent.tcp.pose, self.rail.pose
        inv_q = quat_conj(tcp.q)
        rel_p = quat_rotate(inv_q, rail.p - tcp.p)
        rel_q = quat_mul(inv_q, rail.q)
        self._rel_p = torch.where(start[:, None], rel_p, self._rel_p)
        self._rel_q = torch.where(start[:, None], rel_q, self._rel_q)
        self._attached = (self._attached | start) & closed

    def _after_control_step(self):
        if self.grasp_mode == "attach":
            self._update_attachment()

    def _before_simulation_step(self):
        if self.grasp_mode == "attach":
            self._hold_attached_rail()

    def _hold_attached_rail(self):
        mask = self._attached
        if not bool(mask.any()):
            return
        if self.gpu_sim_enabled:
            self.scene._gpu_fetch_all()  # tcp poses are only fetched once per control step otherwise
        tcp = self.agent.tcp.pose
        p = tcp.p + quat_rotate(tcp.q, self._rel_p)
        q = quat_mul(tcp.q, self._rel_q)
        ang = self.agent.tcp.get_angular_velocity()
        lin = self.agent.tcp.get_linear_velocity() + torch.linalg.cross(ang, p - tcp.p, dim=-1)
        saved = self.scene._reset_mask
        self.scene._reset_mask = mask  # write only the attached envs' rails
        try:
            self.rail.actor.set_pose(Pose.create_from_pq(p[mask], q[mask]))
            self.rail.actor.set_linear_velocity(lin[mask])
            self.rail.actor.set_angular_velocity(ang[mask])
        finally:
            self.scene._reset_mask = saved
        if self.gpu_sim_enabled:
            self.scene.px.gpu_apply_rigid_dynamic_data()

    def is_grasped(self) -> torch.Tensor:
        if self.grasp_mode == "attach":
            return self._attached.clone()
        return (self._jaw_contacts() > CONTACT_FORCE_THRESHOLD).all(dim=1)

    # ------------------------------------------------------------------ env state
    def _get_task_state(self) -> dict:
        state = super()._get_task_state()
        state.update(attached=self._attached.float()[:, None], rel_pose=torch.cat([self._rel_p, self._rel_q], dim=1))
        return state

    def _set_task_state(self, task: dict, env_idx) -> None:
        super()._set_task_state(task, env_idx)
        if "attached" in task:
            self._attached[env_idx] = task["attached"].reshape(-1).to(self.device) > 0.5
            rel = task["rel_pose"].reshape(-1, 7).to(self._rel_p)
            self._rel_p[env_idx] = rel[:, :3]
            self._rel_q[env_idx] = rel[:, 3:]
