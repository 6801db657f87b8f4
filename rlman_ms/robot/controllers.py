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

    def _solve(self, target_pose: Pose) -> torch.Tensor:
        rot = quat_to_matrix(target_pose.q)
        return kin.inverse_kinematics(target_pose.p, rot, q_reference=self.qpos).to(self.qpos.dtype)

    def set_action(self, action):
        action = self._preprocess_action(action)
        self._step = 0
        self._start_qpos = self.qpos
        prev = self._target_pose if self.config.use_target else self.ee_pose_at_base
        self._target_pose = self.compute_target_pose(prev, action)
        self._target_qpos = self._solve(self._target_pose)
        if self.config.interpolate:
            self._step_size = (self._target_qpos - self._start_qpos) / self._sim_steps
        else:
            self.set_drive_targets(self._target_qpos)


class PSMEEPosController(_PSMIKMixin, PDEEPosController):
    config: "PSMEEPosControllerConfig"

    def compute_target_pose(self, prev_ee_pose_at_base, action):
        if self.config.use_delta and self.config.frame == "root_translation":
            return Pose.create_from_pq(prev_ee_pose_at_base.p + action, self._hold_q)
        target = super().compute_target_pose(prev_ee_pose_at_base, action)
        return Pose.create_from_pq(target.p, self._hold_q)


class PSMEEPoseController(_PSMIKMixin, PDEEPoseController):
    config: "PSMEEPoseControllerConfig"


@dataclass
class PSMEEPosControllerConfig(PDEEPosControllerConfig):
    controller_cls = PSMEEPosController


@dataclass
class PSMEEPoseControllerConfig(PDEEPoseControllerConfig):
    controller_cls = PSMEEPoseController
