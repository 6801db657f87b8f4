"""What the rail tasks share: the rail and its placement from the randomisation variables,
the grasp site of the episode, and the two grasp modes.

Grasp modes (`grasp_mode`):
- "attach", the paper's Static+: the rail is grasped when the commanded jaw opening is below
  0.25 of full and the proximity check between the jaws sees the rail (a grasp site within
  4 mm of the point between the jaw tips). While grasped, the rail keeps its pose relative to the
  jaws by a velocity servo: before every physics substep it is given the velocity that carries it
  with the jaws plus a capped pull back to its held pose. It stays a dynamic body, so the table,
  the kidney and the obstacles stop it like any other; held back 6 mm from its held pose, it has
  slipped out of the jaws and is released. The jaws pass through the rail's posts (the hold is the
  attachment's; jaw contacts on the post would fight it) but meet the spine and plate below, so a
  tool pressed down with the rail stands on it. Opening past the threshold releases the rail.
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
from rlman_ms.utils.quat import quat_conj, quat_mul, quat_rotate, quat_to_rotvec

GRASP_MODES = ("attach", "physical")

PHYSICAL_JAW_MAX_VELOCITY = 80.0
"""rad/s, the jaws' speed bound in the physical grasp. A jaw closing on a loose rail while the
wrist whipped near its limit was kicked to PhysX's default bound (100 rad/s) in one substep and
flung the rail 0.4 m (soak, obstacle task, random actions; docs/reliability.md). The driven jaws
close far slower, but contact kicks in expert episodes reach 30-115 rad/s, and the friction grasp
needs them: at 50 rad/s the kidney expert's E6 success fell from 98.5 to 93.5 %. At 80 the soak is
clean, the experts hold (docs/grasping.md) and so does the press test (docs/reliability.md). The
attach grasp holds the rail by its servo, not by the jaws' contact, and keeps PhysX's bound."""
GRASP_JAW_THRESHOLD = 0.25
"""Static+ closes below this commanded opening (paper; the old code used 0.3)."""
GRASP_SENSOR_RANGE = 0.004
"""The proximity sensor between the jaws sees a grasp site within 4 mm of the jaw-tip point."""
CONTACT_FORCE_THRESHOLD = 1e-3
"""Newtons of jaw-on-rail force that count as touching (physical mode)."""
GRASP_SLIP_DISTANCE = 0.006
"""A held rail this far from its held pose (metres) has slipped out of the jaws: released."""
ATTACH_MAX_CORRECTION_SPEED = 0.1
"""m/s: the attachment's pull towards the held pose moves the rail at most 0.5 mm per 5 ms
substep, half the 1 mm contact offset, so PhysX sees every contact before the rail reaches it."""
ATTACH_MAX_CORRECTION_TURN = 2.0
"""rad/s: the same for the turn (0.5 mm at the rail's 48 mm half length)."""
JAW_POST_NO_COLLISION_BIT = 28
"""Collision group 2 bit shared by the jaws and the rail's posts in attach mode: PhysX skips
contacts between shapes that share a group-2 bit (ManiSkill uses bits 29-31 for its own)."""
FIXED_RAIL_XY = (0.015, -0.01)
RAIL_DROP = 0.0015
"""The rail starts this far above the table (flat, at rest) and settles in the first steps:
clear of the 1 mm contact offset, so the contacts of the previous episode are not carried into
the first steps and the same seed gives the same episode in a reused env (to float32 rounding;
a tumbling drop of a tilted rail turned such differences into millimetres)."""
FIXED_GRASP_SITE = 3


def _capped(v: torch.Tensor, limit: float) -> torch.Tensor:
    """Vectors v (B, 3) shortened to at most limit (direction kept)."""
    return v * (limit / torch.linalg.norm(v, dim=-1, keepdim=True).clamp_min(limit))


def rail_off_table(rail_pos: torch.Tensor) -> torch.Tensor:
    """(B,) the rail (its base's centre, (B, 3)) fell off the table, out of the scene."""
    return rail_pos[:, 2] < geo.TABLE_TOP_Z - 0.02


def nearest_site_of(sites: torch.Tensor, point: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Distance (B,) from point (B, 3) to the nearest of sites (B, S, 3), and its index (B,)."""
    return torch.linalg.norm(sites - point[:, None, :], dim=-1).min(dim=1)


class RailTaskMixin:
    """The rail, its placement and its state terms."""

    GRASP_SITE_RANGE = (0, geo.RAIL_NUM_SITES)
    """Sites [lo, hi) a randomised grasp site is drawn from."""

    def _load_rail(self):
        self.rail = PAFRail(self.scene, name="rail", initial_pose=sapien.Pose(p=[*FIXED_RAIL_XY, 0.0]))
        self.rail.step_cache = self.step_cache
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
                # Started at rest, not dropped tilted: PhysX's contact handling depends on the
                # scene's history, and a tumbling rail turned that into episodes that differed
                # by up to a millimetre for the same seed in one env.
                q = rnd.rest_orientation(rnd.sample_rail_orientation(u["rail_orientation"]))
            else:
                q = torch.tensor([1.0, 0.0, 0.0, 0.0]).expand(b, 4)
            z = torch.full((b,), geo.TABLE_TOP_Z + RAIL_DROP)
            pose = Pose.create_from_pq(torch.cat([xy, z[:, None]], dim=1), q) if fixed_pose is None else fixed_pose
            self.rail.actor.set_pose(pose)
            self.rail.actor.set_linear_velocity(torch.zeros(b, 3))
            self.rail.actor.set_angular_velocity(torch.zeros(b, 3))
            self.grasp_site_idx[env_idx] = self.choose_grasp_site(u["grasp_site"] if "grasp_site" in self.randomized else None, b)

    def choose_grasp_site(self, draws: torch.Tensor | None, b: int) -> torch.Tensor:
        """(b,) grasp-site indices: from uniform draws (b, 1) over GRASP_SITE_RANGE, or the fixed
        site where draws is None (grasp_site not randomised)."""
        if draws is None:
            return torch.full((b,), FIXED_GRASP_SITE, dtype=torch.long, device=self.device)
        lo, hi = self.GRASP_SITE_RANGE
        return lo + (draws[:, 0] * (hi - lo)).long().clamp_max(hi - lo - 1)

    @property
    def grasp_site_pos(self) -> torch.Tensor:
        """(B, 3) world position of this episode's grasp site."""
        return self.step_cache.get("grasp_site_pos", lambda: self.rail.grasp_site_position(self.grasp_site_idx))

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
        return rail_off_table(self.rail.pose.p)

    def grasp_evaluation_inputs(self) -> dict:
        """What the grasping tasks' evaluate() reads from the scene (judge() takes it from here)."""
        return dict(site=self.grasp_site_pos, tcp=self.agent.tcp_pos, grasped=self.is_grasped(),
                    jaw_opening=self.agent.jaw_opening, rail_pos=self.rail.pose.p,
                    rail_tilt_deg=self.rail.tilt_deg(), tool_tilt_deg=self.tool_tilt_deg)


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
            # 0.16 N m and the rail swings out; 60 / 10 hold it within 1 mm and 2 deg. 20 velocity
            # iterations: with 10, a rail pinched between the jaws and the table under the tool's
            # full push was shot through the table (1 of 15 press tests, tests/test_grasp.py).
            config.scene_config.solver_position_iterations = 60
            config.scene_config.solver_velocity_iterations = 20
        return config

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self._load_rail()
        b = self.num_envs
        self._attached = torch.zeros(b, dtype=torch.bool, device=self.device)
        self._any_attached = False
        self._rel_p = torch.zeros(b, 3, device=self.device)
        self._rel_q = torch.zeros(b, 4, device=self.device)
        self._rel_q[:, 0] = 1.0
        self._gravity = torch.as_tensor(self.sim_config.scene_config.gravity, dtype=torch.float32, device=self.device)
        if self.grasp_mode == "physical":
            self.agent.limit_jaw_speed(PHYSICAL_JAW_MAX_VELOCITY)
        if self.grasp_mode == "attach":
            # The attachment holds the rail by its post; jaw contacts on the post would fight
            # that hold (the jaws are compliant and their friction turns the post), so the jaws
            # pass through the posts. They still meet the spine and plate below the posts (so a
            # tool pressed down with the rail stands on it) and everything else collides as usual.
            for link in self.agent.jaw_links:
                link.set_collision_group_bit(group=2, bit_idx=JAW_POST_NO_COLLISION_BIT, bit=1)
            for body in self.rail.actor._bodies:
                for shape in self.rail.post_shapes(body):
                    groups = shape.get_collision_groups()
                    groups[2] |= 1 << JAW_POST_NO_COLLISION_BIT
                    shape.set_collision_groups(groups)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        self._attached[env_idx] = False
        self._any_attached = bool(self._attached.any())
        self._place_rail(env_idx, fixed_pose=self._rail_start_pose(env_idx))

    def _rail_start_pose(self, env_idx: torch.Tensor) -> Pose | None:
        """A fixed start pose for the rail, or None to place it from the randomisation."""
        return None

    # ------------------------------------------------------------------ grasping
    def nearest_site(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Distance (B,) from the jaw-tip point to the nearest grasp site, and its index (B,)."""
        return nearest_site_of(self.rail.grasp_site_positions(), self.agent.tcp_pos)

    def _jaw_contacts(self) -> torch.Tensor:
        """(B, 2) jaw-on-rail contact force magnitudes, newtons."""
        forces = [self.scene.get_pairwise_contact_forces(link, self.rail.actor) for link in self.agent.jaw_links]
        return torch.stack([torch.linalg.norm(f, dim=-1) for f in forces], dim=1)

    def _update_attachment(self):
        closed = self.agent.jaw_command < GRASP_JAW_THRESHOLD
        if not bool(closed.any()):  # open jaws hold nothing (the common case while reaching)
            self._attached.zero_()
            self._any_attached = False
            return
        dist, _ = self.nearest_site()
        start = closed & ~self._attached & (dist < GRASP_SENSOR_RANGE)
        tcp, rail = self.agent.tcp.pose, self.rail.pose
        inv_q = quat_conj(tcp.q)
        rel_p = quat_rotate(inv_q, rail.p - tcp.p)
        rel_q = quat_mul(inv_q, rail.q)
        self._rel_p = torch.where(start[:, None], rel_p, self._rel_p)
        self._rel_q = torch.where(start[:, None], rel_q, self._rel_q)
        # A held rail that something stops (the table, the kidney, an obstacle) while the jaws
        # go on slips out of the grasp once it is GRASP_SLIP_DISTANCE from where it was held.
        _, pos_err, _ = self._held_pose_error(tcp, rail)
        slipped = torch.linalg.norm(pos_err, dim=1) > GRASP_SLIP_DISTANCE
        self._attached = (self._attached & ~slipped | start) & closed
        self._any_attached = bool(self._attached.any())  # read once per control step, not per substep

    def _after_control_step(self):
        super()._after_control_step()
        if self.grasp_mode == "attach":
            self._update_attachment()

    def _before_simulation_step(self):
        if self.grasp_mode == "attach":
            self._hold_attached_rail()

    def _held_pose_error(self, tcp: Pose, rail: Pose) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Where the attachment holds the rail (B, 3), and the position (B, 3) and rotation-vector
        (B, 3) errors of the rail from that pose."""
        held_p = tcp.p + quat_rotate(tcp.q, self._rel_p)
        held_q = quat_mul(tcp.q, self._rel_q)
        return held_p, held_p - rail.p, quat_to_rotvec(quat_mul(held_q, quat_conj(rail.q)))

    def _hold_attached_rail(self):
        """The attachment as a velocity servo: before each substep the rail gets the velocity that
        carries it with the jaws (the tcp's motion at its held pose) plus a correction towards the
        held pose, capped so the rail never moves into a surface faster than PhysX makes contacts
        for it. The rail stays a dynamic body: the table, the kidney and the obstacles stop it as
        they stop any body, and a rail that is held back slips out of the grasp
        (_update_attachment)."""
        mask = self._attached
        if not self._any_attached:
            return
        if self.gpu_sim_enabled:
            self.scene._gpu_fetch_all()  # tcp poses are only fetched once per control step otherwise
        tcp = self.agent.tcp.pose
        held_p, pos_err, rot_err = self._held_pose_error(tcp, self.rail.pose)
        dt = self.sim_timestep
        ang = self.agent.tcp.get_angular_velocity()
        lin = self.agent.tcp.get_linear_velocity() + torch.linalg.cross(ang, held_p - tcp.p, dim=-1)
        lin = lin + _capped(pos_err / dt, ATTACH_MAX_CORRECTION_SPEED) - self._gravity * dt  # gravity acts in the substep
        ang = ang + _capped(rot_err / dt, ATTACH_MAX_CORRECTION_TURN)
        saved = self.scene._reset_mask
        self.scene._reset_mask = mask  # write only the attached envs' rails
        try:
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
            self._any_attached = bool(self._attached.any())
            rel = task["rel_pose"].reshape(-1, 7).to(self._rel_p)
            self._rel_p[env_idx] = rel[:, :3]
            self._rel_q[env_idx] = rel[:, 3:]
