"""The PAF rail as a ManiSkill actor, loaded from assets/urdf/paf_rail.urdf, with its grasp
sites and base as batched world quantities."""
from __future__ import annotations

import numpy as np
import sapien
import torch

from mani_skill.utils.structs.actor import Actor

from rlman_ms import geometry as geo
from rlman_ms.assets import urdf_path
from rlman_ms.utils.cache import StepCache
from rlman_ms.utils.quat import quat_rotate, quat_z_axis


def _rotate(q: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Rotate vectors v (B, N, 3) by quaternions q (B, 4)."""
    return quat_rotate(q[:, None, :], v)


def select_sites(sites: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """(B, 3): site index[b] (B,) of each row of sites (B, S, 3)."""
    return sites[torch.arange(sites.shape[0], device=sites.device), index]


class PAFRail:
    """The rail actor plus its geometry. Rail frame: origin at the centre of the base's contact
    plane, x across, y along, z out of the top; the suction cups face -z."""

    def __init__(self, scene, name: str = "rail", initial_pose: sapien.Pose | None = None):
        loader = scene.create_urdf_loader()
        builder = loader.parse(str(urdf_path("paf_rail.urdf")))["actor_builders"][0]
        builder.initial_pose = initial_pose or sapien.Pose(p=[0, 0, 0.0])
        self.actor: Actor = builder.build(name=name)
        self.step_cache = StepCache()  # the env shares its own (rlman_ms.utils.cache)
        dev = scene.device
        self.site_offsets = torch.tensor(geo.rail_site_offsets(), dtype=torch.float32, device=dev)
        w, l, h = geo.RAIL_WIDTH / 2, geo.RAIL_LENGTH / 2, geo.RAIL_HEIGHT
        corners = np.array([[x, y, z] for x in (-w, w) for y in (-l, l) for z in (0.0, h)])
        self.bbox_corners = torch.tensor(corners, dtype=torch.float32, device=dev)

    @staticmethod
    def post_shapes(body) -> list:
        """The collision shapes of the grasp-site posts (the thin cylinders) of one rail body."""
        import sapien.physx as physx

        return [s for s in body.get_collision_shapes()
                if isinstance(s, physx.PhysxCollisionShapeCylinder) and abs(s.radius - geo.RAIL_POST_RADIUS) < 1e-6]

    @property
    def pose(self):
        return self.step_cache.get("rail_pose", lambda: self.actor.pose)

    def grasp_site_positions(self) -> torch.Tensor:
        """(B, 8, 3) world positions of the grasp sites."""
        return self.step_cache.get("rail_sites", self._grasp_site_positions)

    def _grasp_site_positions(self) -> torch.Tensor:
        pose = self.pose
        return self.site_positions_at(pose.p, pose.q)

    def site_positions_at(self, p: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """(B, 8, 3) world positions of the grasp sites of a rail at (p (B, 3), q (B, 4))."""
        return p[:, None, :] + _rotate(q, self.site_offsets.expand(p.shape[0], -1, -1))

    def grasp_site_position(self, index: torch.Tensor) -> torch.Tensor:
        """(B, 3) world position of grasp site index[b] of each env."""
        return select_sites(self.grasp_site_positions(), index)

    def top_normal(self) -> torch.Tensor:
        """(B, 3) unit normal of the rail's top face (the base faces the opposite way)."""
        return quat_z_axis(self.pose.q)

    def tilt_deg(self) -> torch.Tensor:
        """Angle between the rail's top normal and world up, degrees."""
        return torch.rad2deg(torch.arccos(self.top_normal()[:, 2].clamp(-1.0, 1.0)))

    def rest_height(self, q: torch.Tensor, clearance: float = 0.0005) -> torch.Tensor:
        """(B,) base height that keeps a rail with orientation q just above the table."""
        b = q.shape[0]
        lowest = _rotate(q, self.bbox_corners.expand(b, -1, -1))[:, :, 2].min(dim=1).values
        return geo.TABLE_TOP_Z - lowest + clearance
