"""Scripted experts, batched over num_envs.

Each expert is a callable: expert(env) -> action tensor (num_envs, action_dim), computed from
the env's current state (errors, not timers). It works in two parts: `observe(env)` reads what
it needs into a dict of (num_envs, ...) tensors (and the env's scalar settings), and
`plan(state)` turns that into the action with tensor work alone, so the batched planning runs
without a simulator (tests/test_batched.py). An expert plans in its task's default control
mode (`expert.control_mode`); in an env running pd_joint_pos it turns that action into the
joint targets the EE controller would set (the same closed-form IK), which is how the demos
are recorded."""
from __future__ import annotations

import math

import torch
from mani_skill.utils.geometry.rotation_conversions import (
    euler_angles_to_matrix, matrix_to_quaternion, quaternion_to_axis_angle, standardize_quaternion)

from rlman_ms import geometry as geo
from rlman_ms.envs.rail_base import GRASP_SENSOR_RANGE
from rlman_ms.envs.retrieve_rail_kidney import NORMAL_TOLERANCE_DEG
from rlman_ms.robot import kinematics as kin
from rlman_ms.robot.psm import home_qpos
from rlman_ms.utils.quat import quat_mul, quat_to_matrix, quat_z_axis


class Expert:
    control_mode = "pd_ee_delta_pos"

    def observe(self, env) -> dict:
        """What plan() needs from env: (num_envs, ...) tensors, and scalar settings. The tensors
        may be views of the simulator's buffers, which the next step overwrites: clone to keep."""
        raise NotImplementedError

    def plan(self, state: dict) -> torch.Tensor:
        """The action in self.control_mode for the observed state (batched, no env access)."""
        raise NotImplementedError

    def act(self, env) -> torch.Tensor:
        """The action in self.control_mode."""
        return self.plan(self.observe(env))

    def __call__(self, env) -> torch.Tensor:
        mode = env.unwrapped.control_mode
        action = self.act(env)
        if mode == self.control_mode:
            return action
        if mode == "pd_joint_pos":
            return ee_to_joint_action(env, action, self.control_mode)
        raise ValueError(f"{type(self).__name__} acts in {self.control_mode!r} or 'pd_joint_pos', the env uses {mode!r}")


def ee_to_joint_action(env, action: torch.Tensor, ee_mode: str) -> torch.Tensor:
    """A pd_ee_delta_pos / pd_ee_delta_pose action -> the pd_joint_pos action (6 joint targets
    + jaw) that reaches the same target: the step is taken from the current tcp pose, the
    orientation held (tool pointing down, as every episode starts) or turned as the pose
    controller turns it (root-aligned), then solved with the closed-form IK."""
    u = env.unwrapped
    tcp = u.agent.tcp.pose
    return ee_to_joint_targets(u.agent.robot.get_qpos()[:, :6], tcp.p, tcp.q, action, ee_mode, u.step_size, u.agent.rot_step_size)


def ee_to_joint_targets(q: torch.Tensor, tcp_p: torch.Tensor, tcp_q: torch.Tensor, action: torch.Tensor, ee_mode: str,
                        step_size: float, rot_step_size: float) -> torch.Tensor:
    """ee_to_joint_action's tensor part: from the arm joints q (B, 6) and the tcp's world pose."""
    rcm = torch.as_tensor(geo.RCM_POS, dtype=tcp_p.dtype, device=tcp_p.device)
    step = action[:, :3].clamp(-1, 1) * step_size
    target_p = tcp_p - rcm + step
    if ee_mode == "pd_ee_delta_pos":
        home = torch.as_tensor(home_qpos()[None, :6], dtype=torch.float64, device=q.device)
        rot = kin.tcp_pose_matrix(home)[:, :3, :3].to(q.dtype).expand(q.shape[0], 3, 3)
    elif ee_mode == "pd_ee_delta_pose":
        rotvec = action[:, 3:6]
        norm = torch.linalg.norm(rotvec, dim=1, keepdim=True)
        # as ManiSkill's PDEEPoseController: scaled by rot_lower (-sigma_rot), so +a turns by -a sigma_rot
        rotvec = torch.where(norm > 1, rotvec / norm.clamp_min(1e-12), rotvec) * -rot_step_size
        dq = matrix_to_quaternion(euler_angles_to_matrix(rotvec, "XYZ"))
        rot = quat_to_matrix(quat_mul(dq, tcp_q))
    else:
        raise ValueError(f"cannot convert {ee_mode!r} actions to pd_joint_pos")
    joints = kin.inverse_kinematics(target_p, rot, q_reference=q).to(action.dtype)
    return torch.cat([joints, action[:, -1:]], dim=1)


MAX_ACTION = 0.95
"""Experts keep 5 % below full scale: the replay tool's conversion re-derives each step from
the lagging current pose, and a step at exactly full scale would come out just past 1 and be
clipped (then retried)."""


def straight_step(delta_pos: torch.Tensor, step_size: float) -> torch.Tensor:
    """A position action along delta_pos, scaled to fit the [-MAX_ACTION, MAX_ACTION] box
    (direction kept)."""
    a = delta_pos / step_size
    return a / (a.abs().max(dim=1, keepdim=True).values / MAX_ACTION).clamp_min(1.0)


class ReachExpert(Expert):
    """Moves the tool tip straight at env.goal_pos with the jaws open (pd_ee_delta_pos)."""

    def observe(self, env) -> dict:
        u = env.unwrapped
        return dict(tcp=u.agent.tcp_pos, goal=u.goal_pos, step_size=u.step_size)

    def plan(self, state: dict) -> torch.Tensor:
        arm = straight_step(state["goal"] - state["tcp"], state["step_size"])
        return torch.cat([arm, torch.ones(arm.shape[0], 1, device=arm.device)], dim=1)


class PickPlaceExpert(Expert):
    """Approach above the episode's grasp site, descend with the jaws open, close, then carry
    the site to the goal (PickPlaceRail) or lift it (PickRail). Each step's phase follows from
    the current errors, so a lost grasp is simply retried. Where the env has obstacles
    (env.travel_height), it crosses above them: rise, move across, descend."""

    hover = 0.012  # approach height above the site: clears the rail's posts and spine
    lateral_tol = 0.0016
    close_tol = 0.0008
    lift = 0.02

    def __init__(self, carry: bool):
        self.carry = carry

    @staticmethod
    def _via(pos, goal, cross_z, lateral_tol):
        """Next waypoint from pos to goal through height cross_z: rise, cross, then descend."""
        lateral = torch.linalg.norm((goal - pos)[:, :2], dim=1)
        far = lateral > lateral_tol
        rise = far & (pos[:, 2] < cross_z - 0.002)
        above_goal = torch.cat([goal[:, :2], torch.maximum(cross_z, goal[:, 2])[:, None]], dim=1)
        up = torch.cat([pos[:, :2], cross_z[:, None]], dim=1)
        wp = torch.where(far[:, None], above_goal, goal)
        return torch.where(rise[:, None], up, wp)

    def observe(self, env) -> dict:
        u = env.unwrapped
        tcp, site = u.agent.tcp_pos, u.grasp_site_pos
        state = dict(tcp=tcp, site=site, step_size=u.step_size,
                     grasped=u.is_grasped() & (torch.linalg.norm(site - tcp, dim=1) < GRASP_SENSOR_RANGE))
        if self.carry:
            state["goal"] = u.goal_pos
        if hasattr(u, "travel_height"):  # obstacles: the tool-tip heights that clear them
            empty = torch.zeros_like(state["grasped"])
            state["cross_z_empty"], state["cross_z_carrying"] = u.travel_height(empty), u.travel_height(~empty)
        return state

    def plan(self, state: dict) -> torch.Tensor:
        tcp, site, grasped = state["tcp"], state["site"], state["grasped"]
        obstacles = "cross_z_empty" in state
        # Approach: to the hover point above the site (over the obstacles if any), then down.
        hover_z = site[:, 2] + self.hover
        cross_z = torch.maximum(hover_z, state["cross_z_empty"]) if obstacles else hover_z
        lateral = torch.linalg.norm((site - tcp)[:, :2], dim=1)
        if obstacles:
            approach = self._via(tcp, site, cross_z, self.lateral_tol)
        else:
            hover = torch.cat([site[:, :2], hover_z[:, None]], dim=1)
            rise = torch.cat([tcp[:, :2], hover_z[:, None]], dim=1)
            approach = torch.where(((tcp[:, 2] < hover_z - 0.002) & (lateral > 0.003))[:, None], rise, hover)
            approach = torch.where((lateral <= self.lateral_tol)[:, None], site, approach)
        near = torch.linalg.norm(site - tcp, dim=1) <= self.close_tol
        # Carry: the site to the goal (over the obstacles if any), or straight up.
        if self.carry:
            goal = state["goal"]
            if obstacles:
                carry_delta = self._via(site, goal, state["cross_z_carrying"], 0.002) - site
            else:
                carry_delta = goal - site
        else:
            carry_delta = torch.zeros_like(site)
            carry_delta[:, 2] = self.lift
        delta = torch.where(grasped[:, None], carry_delta, approach - tcp)
        delta = torch.where((near & ~grasped)[:, None], torch.zeros_like(delta), delta)
        arm = straight_step(delta, state["step_size"])
        jaw = torch.where(grasped | near, -1.0, 1.0)[:, None]
        return torch.cat([arm, jaw], dim=1)


class KidneyExpert(Expert):
    """RetrieveRailKidney in pd_ee_delta_pose: grasp the rail as PickPlaceExpert does, lift it
    over the kidney, turn it into the env's placement orientation (base up-axis on the site's
    normal, turned about it to where the tool stays inside its joint limits), bring the base
    above the site along the normal, then down onto it. In physical grasp the carry steps are
    shortened where they would swing a joint fast (near the RCM), so the friction grasp holds."""

    standoff = 0.012  # pre-place point along the surface normal
    clearance = 0.015  # crossing height above the kidney's top, for the rail's base
    max_joint_step = 0.06  # rad per step of any rotary joint while carrying (physical grasp)
    turn_below = 0.005  # the rail is turned only once its base is within this of the crossing height

    control_mode = "pd_ee_delta_pose"

    def __init__(self, descend_within_deg: float = 2.0, descend_within_m: float = 0.0015, funnel_m: float | None = None):
        # Gates for leaving the pre-place point: base normal within descend_within_deg of the
        # surface normal and base within descend_within_m of the point, or of the normal line on
        # the way down. The defaults are tight, for clean demos; `labeller()` loosens them.
        # funnel_m: within funnel_m of the normal line, below the standoff, aim at a height over
        # the site that rises from 0 (descend_within_m off the line) to the standoff (funnel_m
        # off), instead of back up to the pre-place point the moment descend_within_m is passed;
        # it rises with the normal error in the same way (0 at descend_within_deg, the standoff
        # at twice that).
        if not 0.0 < descend_within_deg < NORMAL_TOLERANCE_DEG:
            raise ValueError(f"descend_within_deg must lie in (0, {NORMAL_TOLERANCE_DEG}) (the success tolerance), got {descend_within_deg}")
        if not 0.0 < descend_within_m < geo.SUCCESS_THRESHOLD:
            raise ValueError(f"descend_within_m must lie in (0, {geo.SUCCESS_THRESHOLD}) (the success radius), got {descend_within_m}")
        if funnel_m is not None and not descend_within_m < funnel_m <= self.standoff:
            raise ValueError(f"funnel_m must lie in (descend_within_m, standoff] = ({descend_within_m}, {self.standoff}], got {funnel_m}")
        self.descend_within_deg, self.descend_within_m, self.funnel_m = descend_within_deg, descend_within_m, funnel_m
        self.pick = PickPlaceExpert(carry=False)

    @classmethod
    def labeller(cls) -> "KidneyExpert":
        """The expert as a DAgger labeller. A learner's base wanders off the normal line near the
        site; the demo expert labels a state 1.5 mm off the line "back up to the standoff" (12 mm),
        one 1 mm off "down onto the site", and the learner, regressing onto both, hovers between
        them. Here the gates are looser but inside the success tolerance (6 deg, 2.5 mm against
        10 deg, 3 mm) and a 6 mm funnel joins the two labels continuously (it rises with the
        normal error too, so the base is not pressed onto the surface tilted)."""
        return cls(descend_within_deg=6.0, descend_within_m=0.0025, funnel_m=0.006)

    def observe(self, env) -> dict:
        u = env.unwrapped
        state = self.pick.observe(env)
        tcp_pose, rail = u.agent.tcp.pose, u.rail.pose
        target_p, target_n = u.target_site
        state.update(tcp_q=tcp_pose.q, arm_q=u.agent.robot.get_qpos()[:, :6], rail_p=rail.p, rail_q=rail.q,
                     target_p=target_p, target_n=target_n, placement_rotation=u.placement_rail_rotation,
                     kidney_top=u.kidney_top, rot_step_size=u.agent.rot_step_size, physical=u.grasp_mode == "physical")
        return state

    def plan(self, state: dict) -> torch.Tensor:
        tcp, grasped = state["tcp"], state["grasped"]
        # Before the grasp: the pick expert's position steps, turning the tool back to pointing
        # down (its orientation drifts where the IK meets a wrist limit on the way).
        pick = self._pick_action(state)
        # After: turn the rail into the placement orientation and carry the base to the site.
        target_p, target_n = state["target_p"], state["target_n"]
        rotvec = _rotvec_between(state["placement_rotation"], quat_to_matrix(state["rail_q"]))
        up = quat_z_axis(state["rail_q"])
        angle = torch.arccos((up * target_n).sum(-1, keepdim=True).clamp(-1.0, 1.0))  # normal error
        base = state["rail_p"]
        pre = target_p + target_n * self.standoff
        aligned = angle[:, 0] < math.radians(self.descend_within_deg)
        at_pre = torch.linalg.norm(base - pre, dim=1) < self.descend_within_m
        place = target_p + target_n * 0.0005
        cross_z = state["kidney_top"] + self.clearance
        via = PickPlaceExpert._via(base, pre, cross_z, 0.003)
        goal = torch.where((aligned & at_pre)[:, None] | self._on_final(base, target_p, target_n)[:, None], place, via)
        if self.funnel_m is not None:
            funnel = self._funnel_goal(base, target_p, target_n, torch.rad2deg(angle[:, 0]))
            in_funnel = self._in_funnel(base, target_p, target_n)
            goal = torch.where(in_funnel[:, None], funnel, goal)
            # Near the site only the normal matters (success and suction ignore the turn about
            # it): a learner that arrives turned about the normal is labelled to tilt the base
            # onto it, not to spin at full speed to the placement orientation.
            tilt_axis = torch.linalg.cross(up, target_n, dim=-1)
            tilt = tilt_axis / torch.linalg.norm(tilt_axis, dim=1, keepdim=True).clamp_min(1e-9) * angle
            rotvec = torch.where(in_funnel[:, None], tilt, rotvec)
        # Lift the rail clear of the kidney before turning it: turned low, it sweeps into the
        # kidney beside it, which stops it like any body and shakes it out of the grasp.
        low = (base[:, 2] < cross_z - self.turn_below) & ~at_pre & (torch.linalg.norm(base - pre, dim=1) > self.standoff)
        rotvec = torch.where(low[:, None], torch.zeros_like(rotvec), rotvec)
        # The tool turns about the tcp, which carries the base around it: compensate.
        rot_size = state["rot_step_size"]
        rot_step = _capped_turn(rotvec, rot_size)
        swing = _rotate_vec(rot_step, base - tcp) - (base - tcp)
        delta = goal - base - swing
        arm = straight_step(delta, state["step_size"])
        carry = torch.cat([arm, _turn_action(rot_step, rot_size), -torch.ones(arm.shape[0], 1, device=arm.device)], dim=1)
        if state["physical"]:
            carry = self._joint_speed_limited(state, carry)
        return torch.where(grasped[:, None], carry, pick)

    def _joint_speed_limited(self, state, action):
        """action's pose step shortened so that no rotary joint moves more than max_joint_step
        (a friction grasp loses the rail where the shaft or the wrist swings fast)."""
        q = state["arm_q"]
        joints = ee_to_joint_targets(q, state["tcp"], state["tcp_q"], action, self.control_mode, state["step_size"], state["rot_step_size"])
        dq = (joints[:, :6] - q)[:, [0, 1, 3, 4, 5]].abs().max(dim=1).values
        scale = (self.max_joint_step / dq.clamp_min(1e-9)).clamp(max=1.0)[:, None]
        return torch.cat([action[:, :6] * scale, action[:, 6:]], dim=1)

    def _on_final(self, base, target_p, target_n):
        """Already on the final approach: within the standoff, along the normal."""
        along, across = self._along_across(base, target_p, target_n)
        return (along < self.standoff + 0.001) & (across < self.descend_within_m)

    def _along_across(self, base, target_p, target_n):
        """The base's height over the site along the normal and its distance from the normal line."""
        rel = base - target_p
        along = (rel * target_n).sum(-1)
        return along, torch.linalg.norm(rel - along[:, None] * target_n, dim=1)

    def _in_funnel(self, base, target_p, target_n):
        along, across = self._along_across(base, target_p, target_n)
        return (along < self.standoff + 0.001) & (along > -0.005) & (across < self.funnel_m)

    def _funnel_goal(self, base, target_p, target_n, normal_err_deg):
        """On the normal line, at a height that grows with the distance from the line and with
        the normal error (full height at twice descend_within_deg: a base that meets the
        surface tilted slides on it), so the base descends only as it lines up."""
        _, across = self._along_across(base, target_p, target_n)
        off_line = (across - self.descend_within_m) / (self.funnel_m - self.descend_within_m)
        off_normal = (normal_err_deg - self.descend_within_deg) / self.descend_within_deg
        share = torch.maximum(off_line, off_normal).clamp(0.0, 1.0)
        return target_p + target_n * (0.0005 + share * (self.standoff - 0.0005))[:, None]

    def _pick_action(self, state):
        """PickPlaceExpert's approach-and-close step as a 7-D pose action, turning the tool
        towards its home orientation (pointing down; the tcp is the centre of the turn)."""
        a = self.pick.plan(state)
        tcp_q = state["tcp_q"]
        home = torch.as_tensor(home_qpos()[None, :6], dtype=torch.float64, device=tcp_q.device)
        home_rot = kin.tcp_pose_matrix(home)[:, :3, :3].to(tcp_q.dtype).expand(len(tcp_q), 3, 3)
        rot_size = state["rot_step_size"]
        turn = _turn_action(_capped_turn(_rotvec_between(home_rot, quat_to_matrix(tcp_q)), rot_size), rot_size)
        return torch.cat([a[:, :3], turn, a[:, 3:]], dim=1)


def _rotvec_between(goal: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
    """World-frame rotation vectors (B, 3) that turn rotation matrices current onto goal."""
    turn = goal @ current.transpose(1, 2)
    return quaternion_to_axis_angle(standardize_quaternion(matrix_to_quaternion(turn)))


def _capped_turn(rotvec: torch.Tensor, rot_step_size: float) -> torch.Tensor:
    """rotvec shortened to at most rot_step_size (the agent's largest turn per step; direction kept)."""
    return rotvec * (rot_step_size / torch.linalg.norm(rotvec, dim=1, keepdim=True).clamp_min(rot_step_size))


def _turn_action(rot_step: torch.Tensor, rot_step_size: float) -> torch.Tensor:
    """The rotation action for a turn of rot_step: ManiSkill's pose controller turns by
    -rot_step_size per +1 of action."""
    return -rot_step / rot_step_size


def _rotate_vec(rotvec: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate v (B, 3) by rotation vectors (B, 3) (Rodrigues)."""
    angle = torch.linalg.norm(rotvec, dim=1, keepdim=True)
    k = rotvec / angle.clamp_min(1e-12)
    cos, sin = torch.cos(angle), torch.sin(angle)
    return v * cos + torch.linalg.cross(k, v, dim=-1) * sin + k * (k * v).sum(-1, keepdim=True) * (1 - cos)


class RailReachExpert(PickPlaceExpert):
    """ReachRail: PickPlaceExpert's approach (above the site, then down onto it), jaws open."""

    def __init__(self):
        super().__init__(carry=False)

    def plan(self, state: dict) -> torch.Tensor:
        action = super().plan(state)
        done = torch.linalg.norm(state["site"] - state["tcp"], dim=1) <= self.close_tol
        action[:, :3] = torch.where(done[:, None], torch.zeros_like(action[:, :3]), action[:, :3])
        action[:, 3] = 1.0  # never close
        return action


EXPERTS = {
    "RlmanReachTarget-v1": ReachExpert,
    "RlmanReachRail-v1": RailReachExpert,
    "RlmanPickRail-v1": lambda: PickPlaceExpert(carry=False),
    "RlmanPickPlaceRail-v1": lambda: PickPlaceExpert(carry=True),
    "RlmanPickPlaceRailObstacles-v1": lambda: PickPlaceExpert(carry=True),
    "RlmanRetrieveRailKidney-v1": KidneyExpert,
}


LABELLERS = {"RlmanRetrieveRailKidney-v1": KidneyExpert.labeller}
"""Variants of an expert for labelling a learner's states (DAgger); the other tasks' experts
label as they are."""


def make_expert(env_id: str, labeller: bool = False):
    """The scripted expert of env_id (the one the shipped demos come from); labeller=True gives
    its variant for labelling a learner's states, where it has one."""
    if env_id not in EXPERTS:
        raise ValueError(f"no scripted expert for {env_id!r}; experts exist for {sorted(EXPERTS)}")
    if labeller and env_id in LABELLERS:
        return LABELLERS[env_id]()
    return EXPERTS[env_id]()
