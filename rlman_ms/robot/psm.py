"""The dVRK Patient Side Manipulator with the Large Needle Driver as a ManiSkill agent."""
from __future__ import annotations

from copy import deepcopy

import numpy as np
import sapien
import torch

from mani_skill.agents.base_agent import BaseAgent, Keyframe
from mani_skill.agents.controllers import (
    PDJointPosControllerConfig,
    PDJointPosMimicControllerConfig,
)
from mani_skill.agents.registration import register_agent
from mani_skill.utils import sapien_utils

from rlman_ms import geometry as geo
from rlman_ms.assets import urdf_path
from rlman_ms.robot import kinematics as kin
from rlman_ms.utils.cache import StepCache
from rlman_ms.utils.quat import quat_z_axis
from rlman_ms.robot.controllers import PSMEEPosControllerConfig, PSMEEPoseControllerConfig


CONTROL_MODES = ("pd_ee_delta_pos", "pd_ee_delta_pose", "pd_joint_pos", "pd_joint_delta_pos")
"""The agent's control modes (controller keys `arm` and `gripper` in each)."""


def home_qpos() -> np.ndarray:
    """Joint positions (6 arm + 2 jaws) that put the tcp at p_home, tool pointing down, jaws open."""
    depth = geo.RCM_HEIGHT - geo.HOME_HEIGHT
    q3 = depth - kin.WRIST_PITCH_TO_RCM_AT_ZERO - kin.PSM_DH[5].a - kin.TOOL_TIP_LENGTH
    return np.array([0.0, 0.0, q3, 0.0, 0.0, 0.0, kin.JAW_FULL_OPEN, kin.JAW_FULL_OPEN])


@register_agent()
class DVRKPSM(BaseAgent):
    uid = "dvrk_psm"
    urdf_path = str(urdf_path("dvrk_psm.urdf"))
    # Friction on the jaws for the physical grasp of a few-gram rail.
    urdf_config = dict(
        _materials=dict(jaw=dict(static_friction=1.5, dynamic_friction=1.5, restitution=0.0)),
        link=dict(
            jaw_left_link=dict(material="jaw", patch_radius=0.002, min_patch_radius=0.001),
            jaw_right_link=dict(material="jaw", patch_radius=0.002, min_patch_radius=0.001),
        ),
    )
    fix_root_link = True
    disable_self_collisions = True
    keyframes = dict(home=Keyframe(qpos=home_qpos(), pose=sapien.Pose(p=geo.RCM_POS)))

    arm_joint_names = list(kin.ARM_JOINT_NAMES)
    jaw_joint_names = list(kin.JAW_JOINT_NAMES)
    ee_link_name = "tcp"

    # PD gains sized for each joint's moving inertia; force limits are dVRK's ftmax.
    arm_stiffness = [1000.0, 1000.0, 4000.0, 2.0, 1.0, 1.0]
    arm_damping = [8.0, 8.0, 40.0, 0.004, 0.001, 0.001]
    arm_armature = [0.0, 0.0, 0.0, 1e-5, 1e-5, 1e-5]
    """kg m^2 of drive inertia on the roll and wrist joints, as the instrument's motors and cables
    add to the thin tool's own (a 4 mm shaft has 5e-7 kg m^2 about its axis). Without it a contact
    at the jaws spun the roll joint at 70 rad/s within one 5 ms substep and threw the tool 9 cm.
    The damping of these joints is critical for it."""
    arm_force_limit = [j.effort for j in kin.PSM_DH]
    jaw_stiffness = 10.0
    jaw_damping = 0.005
    jaw_force_limit = kin.JAW_EFFORT
    jaw_armature = 1e-6
    """kg m^2 of rotor inertia on each jaw joint. A jaw alone (2 g, 8e-8 kg m^2 about its pivot)
    is too light for PhysX to keep inside its limits when closed jaws are dragged over the table:
    without it they folded back by 1.3 rad and the tool tip went 5 mm into the table."""

    def __init__(self, *args, ee_step_size: float = geo.DEFAULT_STEP_SIZE, rot_step_size: float = 0.1,
                 min_tcp_depth: float = kin.MIN_CARTESIAN_DEPTH, **kwargs):
        # sigma: the largest tool step per control step, per axis (metres); and its rotation analogue.
        self.ee_step_size = float(ee_step_size)
        self.rot_step_size = float(rot_step_size)
        # how close to the RCM the end-effector modes let the tcp come (docs/robot.md)
        self.min_tcp_depth = float(min_tcp_depth)
        super().__init__(*args, **kwargs)

    @property
    def _controller_configs(self):
        gripper = PDJointPosMimicControllerConfig(
            self.jaw_joint_names,
            lower=0.0,
            upper=kin.JAW_FULL_OPEN,
            stiffness=self.jaw_stiffness,
            damping=self.jaw_damping,
            force_limit=self.jaw_force_limit,
            normalize_action=True,  # psi in [-1, 1] -> opening (psi + 1) / 2 of full
            mimic={"jaw_right": {"joint": "jaw_left"}},
        )
        common = dict(stiffness=self.arm_stiffness, damping=self.arm_damping, force_limit=self.arm_force_limit)
        arm_pd_joint_pos = PDJointPosControllerConfig(
            self.arm_joint_names, lower=None, upper=None, normalize_action=False, **common
        )
        # per step: enough for a full sigma tool step anywhere in the workspace (and PD lag)
        delta = np.array([0.1, 0.1, 0.01, 0.2, 0.2, 0.2])
        arm_pd_joint_delta_pos = PDJointPosControllerConfig(
            self.arm_joint_names, lower=-delta, upper=delta, use_delta=True, **common
        )
        sigma = self.ee_step_size
        arm_pd_ee_delta_pos = PSMEEPosControllerConfig(
            joint_names=self.arm_joint_names, pos_lower=-sigma, pos_upper=sigma,
            ee_link=self.ee_link_name, urdf_path=self.urdf_path, min_tcp_depth=self.min_tcp_depth, **common,
        )
        arm_pd_ee_delta_pose = PSMEEPoseControllerConfig(
            joint_names=self.arm_joint_names, pos_lower=-sigma, pos_upper=sigma,
            rot_lower=-self.rot_step_size, rot_upper=self.rot_step_size,
            ee_link=self.ee_link_name, urdf_path=self.urdf_path, min_tcp_depth=self.min_tcp_depth, **common,
        )
        arms = dict(pd_ee_delta_pos=arm_pd_ee_delta_pos, pd_ee_delta_pose=arm_pd_ee_delta_pose,
                    pd_joint_pos=arm_pd_joint_pos, pd_joint_delta_pos=arm_pd_joint_delta_pos)
        return {mode: dict(arm=arms[mode], gripper=deepcopy(gripper)) for mode in CONTROL_MODES}

    def set_action(self, action):
        # BaseAgent checks NaN with numpy on a torch tensor (a warning per step, CPU only).
        action = torch.as_tensor(action, dtype=torch.float32, device=self.device)
        if torch.isnan(action).any():
            raise ValueError(f"action contains NaN: {action}")
        self.controller.set_action(self._clipped(action))

    def _clipped(self, action: torch.Tensor) -> torch.Tensor:
        """action clipped to the controller's action space, so that no value (inf included)
        reaches a controller outside its bounds: the normalised parts to [-1, 1] (as ManiSkill
        clips them), pd_joint_pos's joint targets to the joint limits (ManiSkill does not clip
        those), and the pose controller's rotation part by its length as ManiSkill does, first
        brought to a finite length in the same direction (ManiSkill's norm turned an inf into
        NaN and a 1e38 into no turn at all)."""
        bounds = getattr(self.controller, "_rlman_bounds", None)
        if bounds is None:
            bounds = self.controller._rlman_bounds = self._action_bounds(self.controller)
        low, high, rotation = bounds
        out = torch.maximum(torch.minimum(action, high), low)
        for start in rotation:
            rot = action[..., start:start + 3]
            inf = torch.isinf(rot)
            rot = torch.where(inf.any(-1, keepdim=True), torch.where(inf, torch.sign(rot), torch.zeros_like(rot)), rot)
            largest = rot.abs().amax(-1, keepdim=True)
            rot = torch.where(largest > 1, rot / largest.clamp_min(1.0), rot)  # length now within [1, sqrt 3]
            out = torch.cat([out[..., :start], rot, out[..., start + 3:]], dim=-1)
        return out

    def _action_bounds(self, controller):
        """(low, high, rotation starts) of a controller's flat action: the bounds of its action
        space, open (+-inf) on the rotation parts of pose controllers, which are clipped by
        length instead."""
        from mani_skill.agents.controllers.pd_ee_pose import PDEEPoseController

        space = controller.single_action_space
        low = torch.as_tensor(space.low, dtype=torch.float32, device=self.device).clone()
        high = torch.as_tensor(space.high, dtype=torch.float32, device=self.device).clone()
        parts = getattr(controller, "controllers", {"arm": controller})
        mapping = getattr(controller, "action_mapping", {"arm": (0, low.shape[0])})
        rotation = []
        for uid, part in parts.items():
            if isinstance(part, PDEEPoseController):
                start = mapping[uid][0] + 3
                low[start:start + 3], high[start:start + 3] = -torch.inf, torch.inf
                rotation.append(start)
        return low, high, tuple(rotation)

    def _after_loading_articulation(self):
        # The dVRK arm runs gravity compensation; its links do not sag under gravity.
        for link in self.robot.links:
            for obj in link._objs:
                obj.disable_gravity = True
        armature = dict(zip(self.arm_joint_names, self.arm_armature), **{n: self.jaw_armature for n in self.jaw_joint_names})
        for name, value in armature.items():
            for joint in self.robot.joints_map[name]._objs:
                joint.set_armature([value])

    def limit_jaw_speed(self, max_velocity: float):
        """Bound each jaw joint's speed (rad/s) in PhysX (its default bound is 100 rad/s)."""
        for name in self.jaw_joint_names:
            for joint in self.robot.joints_map[name]._objs:
                joint.set_max_velocity(float(max_velocity))

    def _after_init(self):
        self.step_cache = StepCache()  # the env shares its own (rlman_ms.utils.cache)
        self.tcp = sapien_utils.get_obj_by_name(self.robot.get_links(), self.ee_link_name)
        self.jaw_links = [sapien_utils.get_obj_by_name(self.robot.get_links(), f"{n}_link") for n in self.jaw_joint_names]
        self.shaft_link = sapien_utils.get_obj_by_name(self.robot.get_links(), "tool_main_link")
        self._jaw_qidx = torch.tensor([self.robot.active_joints_map[n].active_index[0] for n in self.jaw_joint_names], device=self.device)

    @property
    def tcp_pose(self):
        return self.step_cache.get("tcp_pose", lambda: self.tcp.pose)

    @property
    def tcp_pos(self):
        return self.tcp_pose.p

    @property
    def jaw_opening(self) -> torch.Tensor:
        """Measured jaw opening in [0, 1] of full (mean of the two jaws)."""
        return self.step_cache.get("jaw_opening", lambda: (self.robot.get_qpos()[:, self._jaw_qidx].mean(dim=1) / kin.JAW_FULL_OPEN).clamp(0.0, 1.0))

    @property
    def jaw_command(self) -> torch.Tensor:
        """Commanded jaw opening in [0, 1] (the drive target the gripper action set)."""
        return self.step_cache.get("jaw_command", lambda: (self.robot.get_drive_targets()[:, self._jaw_qidx].mean(dim=1) / kin.JAW_FULL_OPEN).clamp(0.0, 1.0))

    @property
    def tool_axis(self) -> torch.Tensor:
        """Unit vector along the jaws (tcp z axis) in the world frame, (B, 3)."""
        return quat_z_axis(self.tcp_pose.q)

    def is_static(self, threshold: float = 0.2):
        return torch.max(torch.abs(self.robot.get_qvel()[:, :6]), dim=1)[0] <= threshold
