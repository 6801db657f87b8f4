"""Batched kinematics of the dVRK PSM with the Large Needle Driver, from the modified DH table.

Frames follow Craig's modified DH convention, as dVRK's PSM.json: frame i is reached from
frame i-1 by RotX(alpha) TransX(a) RotZ(theta + offset) TransZ(d). Frame 0 is the RCM frame
(z up; at q = 0 the shaft points along -z). All functions take torch tensors with a leading
batch dimension and work on any device and floating dtype.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

HALF_PI = math.pi / 2


@dataclass(frozen=True)
class DHJoint:
    name: str
    prismatic: bool
    alpha: float
    a: float
    d: float
    theta_offset: float
    lower: float
    upper: float
    effort: float


# docs/robot.md, "Modified DH table". For the prismatic joint d = q + d (the -0.4318 offset).
PSM_DH = (
    DHJoint("outer_yaw", False, HALF_PI, 0.0, 0.0, HALF_PI, -1.588, 1.588, 3.3),
    DHJoint("outer_pitch", False, -HALF_PI, 0.0, 0.0, -HALF_PI, -0.925, 0.925, 3.3),
    DHJoint("outer_insertion", True, HALF_PI, 0.0, -0.4318, 0.0, 0.0, 0.240, 9.9),
    DHJoint("outer_roll", False, 0.0, 0.0, 0.4162, 0.0, -4.538, 4.538, 0.33),
    DHJoint("outer_wrist_pitch", False, -HALF_PI, 0.0, 0.0, -HALF_PI, -1.396, 1.396, 0.25),
    DHJoint("outer_wrist_yaw", False, -HALF_PI, 0.0091, 0.0, -HALF_PI, -1.396, 1.396, 0.20),
)
ARM_JOINT_NAMES = tuple(j.name for j in PSM_DH)
JAW_JOINT_NAMES = ("jaw_left", "jaw_right")
JAW_EFFORT = 0.16
JAW_FULL_OPEN = 0.4106
"""rlman opens each jaw to 0.4106 rad; action/opening 1 maps to this angle per jaw."""
JAW_LIMIT = math.radians(30.0)
"""Hardware range of one jaw (the LND manual: 0 .. 30 degrees per jaw)."""
TOOL_TIP_LENGTH = 0.0102
"""From the wrist-yaw axis (dVRK's control point) to the jaw tips, as SurRoL and rlman."""
WRIST_PITCH_TO_RCM_AT_ZERO = PSM_DH[2].d + PSM_DH[3].d
"""-0.0156: at q3 = 0 the wrist-pitch axis is 15.6 mm before the RCM."""
# dVRK's tooltip-offset rotation for the LND: tool z along the jaws (frame 6's y).
TOOL_ROTATION = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]])

SHAFT_RADIUS = 0.0042
"""The instrument shaft's radius (8.4 mm diameter; docs/robot.md)."""
JAW_LENGTH, JAW_WIDTH, JAW_THICKNESS = 0.0121, 0.0048, 0.0030
JAW_CAPSULE_RADIUS = 0.003
"""Radius of the capsule that bounds the closed jaws in the tool's collision model below."""
MIN_CARTESIAN_DEPTH = 0.04
"""The end-effector controllers keep the tcp at least this far below the RCM (metres) by default.
Closer, the shaft direction turns fast with the tip (a 5 mm step 24 mm below the RCM swung the
outer pitch by 0.8 rad and the tip 18 mm); the dVRK itself gives Cartesian control only with the
shaft 45 mm past the RCM. The position-only tasks' targets and starts lie 6 cm or more below it;
the kidney task lifts the rail over the kidney and allows 25 mm (docs/robot.md)."""
MIN_WRIST_DEPTH = 0.005
"""Closer than this to the RCM the IK keeps the shaft direction (see inverse_kinematics)."""

ARM_LOWER = np.array([j.lower for j in PSM_DH])
ARM_UPPER = np.array([j.upper for j in PSM_DH])


def _dh_matrix(alpha: float, a: float, theta: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
    """RotX(alpha) TransX(a) RotZ(theta) TransZ(d), batched over theta/d: (B, 4, 4)."""
    ct, st = torch.cos(theta), torch.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    zero, one = torch.zeros_like(theta), torch.ones_like(theta)
    rows = [
        [ct, -st, zero, zero + a],
        [st * ca, ct * ca, zero - sa, -sa * d],
        [st * sa, ct * sa, zero + ca, ca * d],
        [zero, zero, zero, one],
    ]
    return torch.stack([torch.stack(r, dim=-1) for r in rows], dim=-2)


def tool_tip_transform(dtype=torch.float64, device=None) -> torch.Tensor:
    """Frame 6 -> tcp (the point between the jaw tips, z along the jaws)."""
    t = torch.eye(4, dtype=dtype, device=device)
    t[:3, :3] = torch.as_tensor(TOOL_ROTATION, dtype=dtype, device=device)
    t[:3, 3] = torch.tensor([0.0, TOOL_TIP_LENGTH, 0.0], dtype=dtype, device=device)
    return t


def forward_kinematics(q: torch.Tensor) -> torch.Tensor:
    """Frames 1..6 and the tcp in the RCM frame for arm joints q (B, 6): (B, 7, 4, 4)."""
    frames = []
    t = torch.eye(4, dtype=q.dtype, device=q.device).expand(q.shape[0], 4, 4)
    for i, j in enumerate(PSM_DH):
        if j.prismatic:
            theta = torch.full_like(q[:, i], j.theta_offset)
            d = q[:, i] + j.d
        else:
            theta = q[:, i] + j.theta_offset
            d = torch.full_like(q[:, i], j.d)
        t = t @ _dh_matrix(j.alpha, j.a, theta, d)
        frames.append(t)
    frames.append(t @ tool_tip_transform(q.dtype, q.device))
    return torch.stack(frames, dim=1)


def tcp_pose_matrix(q: torch.Tensor) -> torch.Tensor:
    return forward_kinematics(q)[:, -1]


def _wrap_near(angle: torch.Tensor, reference: torch.Tensor) -> torch.Tensor:
    """angle + 2 pi k closest to reference (the roll joint spans more than one turn)."""
    return angle + 2 * math.pi * torch.round((reference - angle) / (2 * math.pi))


def _frame3_rotation(q1: torch.Tensor, q2: torch.Tensor) -> torch.Tensor:
    """Rotation of frame 3 (the shaft frame, z along the shaft) from yaw and pitch, (B, 3, 3)."""
    s1, c1, s2, c2 = torch.sin(q1), torch.cos(q1), torch.sin(q2), torch.cos(q2)
    x3 = torch.stack([-s1 * s2, -c2, s2 * c1], dim=-1)
    z3 = torch.stack([s1 * c2, -s2, -c1 * c2], dim=-1)
    y3 = torch.linalg.cross(z3, x3, dim=-1)
    return torch.stack([x3, y3, z3], dim=-1)


_CONSTANTS: dict = {}


def constant_tensor(name: str, value, like: torch.Tensor, transpose: bool = False) -> torch.Tensor:
    """value as a tensor of like's dtype and device, built once per name and kind (the IK and the
    controllers use these every step)."""
    key = (name, like.dtype, like.device)
    if key not in _CONSTANTS:
        t = torch.as_tensor(value, dtype=like.dtype, device=like.device)
        _CONSTANTS[key] = t.T.contiguous() if transpose else t
    return _CONSTANTS[key]


def inverse_kinematics(
    tcp_pos: torch.Tensor,
    tcp_rot: torch.Tensor,
    q_reference: torch.Tensor | None = None,
    clip_to_limits: bool = True,
) -> torch.Tensor:
    """Closed-form PSM inverse kinematics.

    tcp_pos (B, 3) and tcp_rot (B, 3, 3) give the tcp pose in the RCM frame. Position comes from
    yaw, pitch and insertion (the shaft line through the RCM and the wrist-pitch axis),
    orientation from roll and the two wrist joints. q_reference (B, 6) picks the roll branch
    nearest the current one. With clip_to_limits the result is clipped to the joint limits,
    so an unreachable target moves the tool as far as the limits allow.
    """
    eps = torch.finfo(tcp_pos.dtype).eps
    r6 = tcp_rot @ constant_tensor("tool_rotation_T", TOOL_ROTATION, tcp_rot, transpose=True)
    y6, z6 = r6[:, :, 1], r6[:, :, 2]
    o6 = tcp_pos - TOOL_TIP_LENGTH * y6
    # The current shaft direction (from the reference joints, else straight down).
    if q_reference is not None:
        ref = q_reference.to(o6.dtype)
        s1, c1, s2, c2 = torch.sin(ref[:, 0]), torch.cos(ref[:, 0]), torch.sin(ref[:, 1]), torch.cos(ref[:, 1])
        shaft_ref = torch.stack([s1 * c2, -s2, -c1 * c2], dim=-1)
    else:
        shaft_ref = torch.tensor([0.0, 0.0, -1.0], dtype=o6.dtype, device=o6.device).expand_as(o6)
    # The shaft, the wrist link (x5) and the yaw axis (z6) are coplanar, and the plane holds the RCM.
    normal = torch.linalg.cross(z6, o6, dim=-1)
    x5 = torch.linalg.cross(normal, z6, dim=-1)
    x5 = x5 / torch.linalg.norm(x5, dim=-1, keepdim=True).clamp_min(eps)
    # x5 points distally: within +-80 deg wrist pitch of the shaft.
    x5 = torch.where((x5 * shaft_ref).sum(-1, keepdim=True) < 0, -x5, x5)
    o5 = o6 - PSM_DH[5].a * x5
    # Within MIN_WRIST_DEPTH of the RCM (or behind it, inside the cannula) the shaft direction
    # o5 / |o5| is ill-conditioned: keep the reference shaft direction and only retract/insert.
    along = (o5 * shaft_ref).sum(-1)
    dist = torch.linalg.norm(o5, dim=-1)
    near_rcm = along < MIN_WRIST_DEPTH
    shaft = torch.where(near_rcm[:, None], shaft_ref, o5 / dist.clamp_min(eps)[:, None])
    depth = torch.where(near_rcm, along, dist)
    q1 = torch.atan2(shaft[:, 0], -shaft[:, 2])
    q2 = torch.atan2(-shaft[:, 1], torch.linalg.norm(shaft[:, [0, 2]], dim=-1))
    q3 = depth - WRIST_PITCH_TO_RCM_AT_ZERO
    # Orientation: R3^T R6 = RotZ(q4) RotX(-pi/2) RotZ(q5 - pi/2) RotX(-pi/2) RotZ(q6 - pi/2).
    r3 = _frame3_rotation(q1, q2)
    m = r3.transpose(1, 2) @ r6
    q5 = torch.atan2(-m[:, 2, 2], torch.linalg.norm(m[:, 2, :2], dim=-1))
    q6 = torch.atan2(m[:, 2, 0], m[:, 2, 1])
    q4 = torch.atan2(m[:, 1, 2], m[:, 0, 2])
    if q_reference is not None:
        q4 = _wrap_near(q4, q_reference[:, 3].to(q4.dtype))
    q = torch.stack([q1, q2, q3, q4, q5, q6], dim=1)
    if clip_to_limits:
        lower = torch.as_tensor(ARM_LOWER, dtype=q.dtype, device=q.device)
        upper = torch.as_tensor(ARM_UPPER, dtype=q.dtype, device=q.device)
        q = torch.maximum(torch.minimum(q, upper), lower)
    return q


def shaft_distance_to_rcm(frames: torch.Tensor) -> torch.Tensor:
    """Distance (B,) from the RCM (origin) to the shaft line through frames 3 and 4."""
    o3, o4 = frames[:, 2, :3, 3], frames[:, 3, :3, 3]
    axis = (o4 - o3) / torch.linalg.norm(o4 - o3, dim=-1, keepdim=True)
    return torch.linalg.norm(torch.linalg.cross(-o3, axis, dim=-1), dim=-1)


def tool_capsule_points(tcp: torch.Tensor, wrist: torch.Tensor, shaft_distances: torch.Tensor,
                        toward: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The tool as spheres for clearance and contact checks: 6 points on the jaws from the tcp to
    the wrist-pitch axis (radius JAW_CAPSULE_RADIUS), then points on the shaft at
    shaft_distances (metres, (S,)) from the wrist towards `toward` (the RCM; radius SHAFT_RADIUS).
    tcp, wrist (..., 3), toward broadcastable to them. Returns points (..., 6 + S, 3) and radii
    (6 + S,)."""
    fractions = torch.linspace(0.0, 1.0, 6, device=tcp.device, dtype=tcp.dtype)
    up = toward - wrist
    up = up / torch.linalg.norm(up, dim=-1, keepdim=True).clamp_min(1e-9)
    jaws = tcp[..., None, :] + (wrist - tcp)[..., None, :] * fractions[:, None]
    shaft = wrist[..., None, :] + up[..., None, :] * shaft_distances.to(tcp)[:, None]
    radii = torch.cat([torch.full((6,), JAW_CAPSULE_RADIUS, device=tcp.device, dtype=tcp.dtype),
                       torch.full((len(shaft_distances),), SHAFT_RADIUS, device=tcp.device, dtype=tcp.dtype)])
    return torch.cat([jaws, shaft], dim=-2), radii
