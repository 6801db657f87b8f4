"""End-effector controllers for the PSM that use the closed-form DH inverse kinematics.

They subclass ManiSkill's PDEEPosController / PDEEPoseController (same configs, action spaces,
frames and target bookkeeping), so ManiSkill's replay tool converts pd_joint_pos demos into
them. What differs is the IK: closed-form and batched, identical on CPU and GPU, and never
silent: an unreachable target is clipped to the joint limits, so the tool moves as far as
they allow instead of freezing.
"""
from __future__ import annotations

from dataclasses import dataclass

import torch

from mani_skill.agents.controllers.base_controller import BaseController
from mani_skill.agents.controllers.pd_ee_pose import (
    PDEEPosController,
    PDEEPosControllerConfig,
    PDEEPoseController,
    PDEEPoseControllerConfig,
)
from mani_skill.utils import sapien_utils
from mani_skill.utils.structs import Pose

from rlman_ms.robot import kinematics as kin
from rlman_ms.utils.quat import quat_conj, quat_mul, quat_rotate, quat_to_matrix


STEP_BOUND = 1.25
"""A clipped IK solution may put the tcp at most this many times the commanded step away..."""
STEP_SLACK = 0.0005
"""...plus this many metres (the tool lags its targets by a fraction of a millimetre)."""


def held_orientation_target(prev_p: torch.Tensor, delta_p: torch.Tensor, hold_q: torch.Tensor):
    """pd_ee_delta_pos's target in the root frame: the position stepped by delta_p (B, 3), the
    orientation held at hold_q (B, 4), the one the episode started with."""
    return prev_p + delta_p, hold_q


def joint_targets(target_p: torch.Tensor, target_q: torch.Tensor, q_now: torch.Tensor, tcp_now_p: torch.Tensor,
                  min_tcp_depth: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The end-effector controllers' IK, batched and pure: the target tcp (root frame, at the RCM,
    z up; (B, 3) and (B, 4) wxyz) kept min_tcp_depth below the RCM, then solved in closed form
    near q_now (B, 6). Joints past their limits are clipped; where the clipped solution would put
    the tcp much farther from tcp_now_p than the step asked for (near a wrist or pitch limit the
    closed form can land on another branch: the tool tip jumped 18 mm for a 5 mm step), the joints
    stay at q_now. Returns (the kept target position, the joint targets)."""
    target_p = torch.cat([target_p[:, :2], target_p[:, 2:].clamp(max=-min_tcp_depth)], dim=1)
    q = kin.inverse_kinematics(target_p, quat_to_matrix(target_q), q_reference=q_now, clip_to_limits=False)
    lower, upper = kin.constant_tensor("arm_lower", kin.ARM_LOWER, q), kin.constant_tensor("arm_upper", kin.ARM_UPPER, q)
    clipped = torch.maximum(torch.minimum(q, upper), lower).to(q_now.dtype)
    if bool(((q < lower) | (q > upper)).any()):
        reach = torch.linalg.norm(target_p - tcp_now_p, dim=1)
        lands = kin.tcp_pose_matrix(clipped.double())[:, :3, 3].to(tcp_now_p.dtype)
        ok = torch.linalg.norm(lands - tcp_now_p, dim=1) <= STEP_BOUND * reach + STEP_SLACK
        clipped = torch.where(ok[:, None], clipped, q_now)
    return target_p, clipped


class _PSMIKMixin:
    """Replaces the stock Pinocchio / pytorch-kinematics IK with the PSM's closed form."""

    _hold_q = None

    def _initialize_joints(self):
        self.initial_qpos = None
        BaseController._initialize_joints(self)
        names = [j.name for j in self.joints]
        if tuple(names) != kin.ARM_JOINT_NAMES:
            raise ValueError(f"PSM IK controller needs the joints {kin.ARM_JOINT_NAMES}, got {tuple(names)}")
        self.ee_link = sapien_utils.get_obj_by_name(self.articulation.get_links(), self.config.ee_link)
        if self.config.root_link_name is not None:
            self.root_link = sapien_utils.get_obj_by_name(self.articulation.get_links(), self.config.root_link_name)
        else:
            self.root_link = self.articulation.root

    @property
    def ee_pose_at_base(self):
        # The PSM's root is fixed at the RCM: cache its pose instead of re-reading and inverting it.
        if getattr(self, "_root_pq", None) is None:
            root = self.root_link.pose
            self._root_pq = (root.p.clone(), quat_conj(root.q))
        ee = self.ee_link.pose
        root_p, root_q_inv = self._root_pq
        return Pose.create_from_pq(quat_rotate(root_q_inv, ee.p - root_p), quat_mul(root_q_inv, ee.q))

    def reset(self):
        super().reset()
        # pd_ee_delta_pos holds the tool orientation the episode (or control mode) started with.
        current = self.ee_pose_at_base.q
        if self._hold_q is None:
            self._hold_q = current.clone()
        else:
            self._hold_q[self.scene._reset_mask] = current[self.scene._reset_mask]

    def set_action(self, action):
        action = self._preprocess_action(action)
        self._step = 0
        self._start_qpos = self.qpos
        now = self.ee_pose_at_base
        prev = self._target_pose if self.config.use_target else now
        target = self.compute_target_pose(prev, action)
        target_p, self._target_qpos = joint_targets(target.p, target.q, self.qpos, now.p, self.config.min_tcp_depth)
        self._target_pose = Pose.create_from_pq(target_p, target.q)
        if self.config.interpolate:
            self._step_size = (self._target_qpos - self._start_qpos) / self._sim_steps
        else:
            self.set_drive_targets(self._target_qpos)


class PSMEEPosController(_PSMIKMixin, PDEEPosController):
    config: "PSMEEPosControllerConfig"

    def compute_target_pose(self, prev_ee_pose_at_base, action):
        if self.config.use_delta and self.config.frame == "root_translation":
            return Pose.create_from_pq(*held_orientation_target(prev_ee_pose_at_base.p, action, self._hold_q))
        target = super().compute_target_pose(prev_ee_pose_at_base, action)
        return Pose.create_from_pq(target.p, self._hold_q)


class PSMEEPoseController(_PSMIKMixin, PDEEPoseController):
    config: "PSMEEPoseControllerConfig"


@dataclass
class PSMEEPosControllerConfig(PDEEPosControllerConfig):
    min_tcp_depth: float = kin.MIN_CARTESIAN_DEPTH
    """The target tcp is kept this far below the RCM (metres)."""
    controller_cls = PSMEEPosController


@dataclass
class PSMEEPoseControllerConfig(PDEEPoseControllerConfig):
    min_tcp_depth: float = kin.MIN_CARTESIAN_DEPTH
    """The target tcp is kept this far below the RCM (metres)."""
    controller_cls = PSMEEPoseController
