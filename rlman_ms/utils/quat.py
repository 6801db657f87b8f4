"""Small batched quaternion helpers (wxyz, as SAPIEN), cheaper than the general ones in the
step path. Broadcasting over leading dimensions."""
from __future__ import annotations

import torch


def quat_rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4)."""
    w, xyz = q[..., :1], q[..., 1:]
    t = 2.0 * torch.linalg.cross(xyz.expand_as(v), v, dim=-1)
    return v + w * t + torch.linalg.cross(xyz.expand_as(v), t, dim=-1)


def quat_mul(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    aw, ax, ay, az = a.unbind(-1)
    bw, bx, by, bz = b.unbind(-1)
    return torch.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], dim=-1)


def quat_conj(q: torch.Tensor) -> torch.Tensor:
    return q * torch.tensor([1.0, -1.0, -1.0, -1.0], dtype=q.dtype, device=q.device)


def quat_to_rotvec(q: torch.Tensor) -> torch.Tensor:
    """Rotation vectors (..., 3) of unit quaternions q (..., 4), the shorter way round."""
    q = torch.where(q[..., :1] < 0, -q, q)
    xyz = q[..., 1:]
    n = torch.linalg.norm(xyz, dim=-1, keepdim=True)
    # 2 atan2(n, w) / n, which tends to 2 / w as n -> 0
    scale = torch.where(n > 1e-7, 2.0 * torch.atan2(n, q[..., :1]) / n.clamp_min(1e-7), 2.0 / q[..., :1])
    return xyz * scale


def quat_z_axis(q: torch.Tensor) -> torch.Tensor:
    """Third column of the rotation matrix of q: the rotated z axis, (..., 3)."""
    w, x, y, z = q.unbind(-1)
    return torch.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], dim=-1)


def quat_to_matrix(q: torch.Tensor) -> torch.Tensor:
    w, x, y, z = q.unbind(-1)
    return torch.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], dim=-1).reshape(*q.shape[:-1], 3, 3)


def angle_between_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Angle in degrees between unit vectors a and b (..., 3). The dot product is written out
    term by term so that it rounds the same for any batch shape: the tasks' evaluate() and the
    goal wrapper's compute_reward (rlman_ms.learning) must agree bit for bit."""
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    return torch.rad2deg(torch.arccos(dot.clamp(-1.0, 1.0)))
