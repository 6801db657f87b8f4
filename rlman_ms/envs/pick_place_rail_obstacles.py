"""RlmanPickPlaceRailObstacles-v1: pick-and-place among three cuboid obstacles standing for
anatomy, whose centroids and volumes are context in the state (the paper's context experiment)."""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import sapien
import torch

from mani_skill.utils.building import actors
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose

from rlman_ms import geometry as geo
from rlman_ms.envs.pick_place_rail import RlmanPickPlaceRailEnv
from rlman_ms.robot import kinematics as kin
from rlman_ms.utils.quat import quat_mul, quat_rotate, quat_to_matrix

OBSTACLE_SIDES = ((0.030, 0.030, 0.030), (0.010, 0.020, 0.040), (0.040, 0.010, 0.010))
"""Reference sides l0 (x, y, z) of the old scene's three obstacles, metres."""
SIDE_JITTER = 0.002
"""Each side is re-drawn uniformly in l0 +- 2 mm at every reset."""
CANDIDATES = 64
"""Placement candidates tried per obstacle (batched); the first valid one is used."""
CLEARANCE = 0.006
"""Obstacles keep this far from the rail, the tool and the placed rail at reset."""
TILTED_RAIL_CLEARANCE = 0.014
"""A tilted rail's predicted resting footprint is within about 6.5 mm of where it lands."""
GRASP_SWING_DEG = (0.0, -5.0, 10.0, 20.0, 30.0, 38.0)
"""Turns (deg, away from the x axis) of the rail about its grasp site sampled when the jaws
close; the first is the rail as it lies."""
CONTACT_MARGIN = 0.0005
"""A tool or rail surface closer than this to an obstacle counts as a collision."""
SHIELD_ROUNDS = 8
"""Projections per step of shield_action (each onto the most violated clearance constraint)."""
SHIELD_PUSH_GAP = 0.005
"""shield_action counts a rail within this of the jaws as moved by them, as if held: the jaws
push a rail they touch along (a tested policy pushed rails into obstacles so)."""
PARK_POS = (0.0, 0.35, -0.5)
"""Where an obstacle with no valid placement goes (below the scene; rare)."""
# Corner signs of the 8 pieces that tile each obstacle.
_CORNERS = torch.tensor([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=torch.float32)


def _box_bounds(centre: torch.Tensor, size: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Lower and upper corners of axis-aligned boxes from their centres and side lengths."""
    return centre - size / 2, centre + size / 2


def _points_to_aabb_dist(points: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Distance from points (B, N, 3) to axis-aligned boxes (B, K, 3): (B, N, K); 0 inside."""
    p = points[:, :, None, :]
    gap = torch.maximum(lo[:, None] - p, p - hi[:, None]).clamp_min(0.0)
    return torch.linalg.norm(gap, dim=-1)


def _offsets_to_aabb(points: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """Offsets (B, N, K, 3) from points (B, N, 3) to the nearest point of each box (B, K, 3); 0 inside."""
    p = points[:, :, None]
    return torch.maximum(torch.minimum(p, hi[:, None]), lo[:, None]) - p


def _obb_aabb_overlap(centre, axes, half, lo, hi, margin) -> torch.Tensor:
    """Separating-axis test of oriented boxes (B, 3), (B, 3, 3) columns, (3,) against AABBs
    (B, K, 3) grown by margin: (B, K) True where they overlap. All 15 axes at once."""
    b_c = (lo + hi) / 2
    b_h = (hi - lo) / 2 + margin
    t = b_c - centre[:, None, :]  # (B, K, 3)
    a = axes.transpose(1, 2)  # rows = the rail's axes, (B, 3, 3)
    eye = torch.eye(3, device=centre.device).expand_as(a)
    cross = torch.linalg.cross(a[:, :, None, :].expand(-1, 3, 3, 3), eye[:, None, :, :].expand(-1, 3, 3, 3), dim=-1)
    cand = torch.cat([a, eye, cross.reshape(-1, 9, 3)], dim=1)  # (B, 15, 3)
    n = torch.linalg.norm(cand, dim=-1, keepdim=True)
    valid = n[..., 0] > 1e-6  # parallel edges give a zero cross product: no axis
    L = cand / n.clamp_min(1e-6)
    ra = ((a @ L.transpose(1, 2)).abs() * half[None, :, None]).sum(1)  # (B, 15)
    rb = (L[:, None, :, :].abs() * b_h[:, :, None, :]).sum(-1)  # (B, K, 15)
    dist = (t[:, :, None, :] * L[:, None, :, :]).sum(-1).abs()  # (B, K, 15)
    separated = valid[:, None, :] & (dist > ra[:, None, :] + rb)
    return ~separated.any(dim=-1)


@register_env("RlmanPickPlaceRailObstacles-v1", max_episode_steps=100)
class RlmanPickPlaceRailObstaclesEnv(RlmanPickPlaceRailEnv):
    """**Task:** PickPlaceRail with three cuboid obstacles (old-scene sides 30x30x30, 10x20x40 and
    40x10x10 mm, each side re-drawn in l0 +- 2 mm every reset), placed near the carry path
    between the rail and the target, never overlapping the rail, the tool, the target or the
    rail's footprint when placed at the target. The jaws closing on a post turn a rail that
    lies away from the x axis further round (up to about 30 deg): obstacles also keep clear of
    that swing, there and at the target (an obstacle inside it is hit by the grasp itself, which
    no expert acting in pd_ee_delta_pos can avoid). Each obstacle is tiled exactly by 8 kinematic
    boxes, so what is rendered, what collides and the state's centroid and volume agree.

    **State** adds per obstacle its centroid (normalised like positions) and volume / omega^3.

    **Fail:** a contact (within 0.5 mm) of the tool (shaft, wrist, jaws) or the rail with an
    obstacle, which ends the episode, or the rail leaving the table.

    **Randomisations:** as RlmanPickPlaceRail-v1 (default grasp_site, rail_pos, target); the
    obstacle sizes and placements are drawn at every reset.
    """

    def _load_scene(self, options: dict):
        super()._load_scene(options)
        self.obstacle_pieces = []
        colors = ([0.8, 0.45, 0.35, 1], [0.75, 0.6, 0.3, 1], [0.6, 0.4, 0.55, 1])
        for k, l0 in enumerate(OBSTACLE_SIDES):
            piece_half = [(s - SIDE_JITTER) / 2 for s in l0]
            pieces = [
                actors.build_box(self.scene, half_sizes=piece_half, color=colors[k], name=f"obstacle_{k}_{i}",
                                 body_type="kinematic", initial_pose=sapien.Pose(p=PARK_POS))
                for i in range(8)
            ]
            self.obstacle_pieces.append(pieces)
        dev = self.device
        self._piece_half = torch.tensor([[(s - SIDE_JITTER) / 2 for s in l0] for l0 in OBSTACLE_SIDES], device=dev)
        self.obstacle_size = torch.tensor(OBSTACLE_SIDES, device=dev).expand(self.num_envs, -1, -1).clone()
        self.obstacle_centre = torch.tensor(PARK_POS, device=dev).expand(self.num_envs, 3, 3).clone()
        # constants of the contact geometry, made once
        self._rail_half = torch.tensor([geo.RAIL_WIDTH / 2, geo.RAIL_LENGTH / 2, geo.RAIL_HEIGHT / 2], device=dev)
        self._rail_box_offset = torch.tensor([0.0, 0.0, geo.RAIL_HEIGHT / 2], device=dev)
        self._rcm = torch.as_tensor(geo.RCM_POS, dtype=torch.float32, device=dev)
        self._shaft_samples = torch.arange(0.0, 0.07, 0.002, device=dev)  # 7 cm of shaft, every 2 mm
        # obstacle_offsets' points along the rail: ends, quarters, middle (offsets from its centre)
        self._rail_samples = torch.tensor([-1.0, -0.5, 0.0, 0.5, 1.0], device=dev) * self._rail_half[1]
        # shield_action's points on the rail box's surface: 21 cross-sections along its length,
        # each its 4 corners and 4 edge middles (offsets from the box centre, rail frame)
        ring = torch.tensor([[sx, sz] for sx, sz in ((-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1))], device=dev)
        along = torch.linspace(-1.0, 1.0, 21, device=dev)
        h = self._rail_half
        self._rail_surface = torch.stack([ring[None, :, 0].expand(21, -1) * h[0], along[:, None].expand(-1, 8) * h[1],
                                          ring[None, :, 1].expand(21, -1) * h[2]], dim=-1).reshape(-1, 3)

    def _draw_uniforms(self, env_idx):
        u = super()._draw_uniforms(env_idx)
        # obstacle sides (9) and placement candidates (3 obstacles x CANDIDATES x 2)
        extra = self._batched_episode_rng[env_idx].uniform(size=9 + 3 * CANDIDATES * 2)
        extra = torch.as_tensor(np.asarray(extra).reshape(len(env_idx), -1), dtype=torch.float32, device=self.device)
        u["obstacle_sides"] = extra[:, :9].reshape(-1, 3, 3)
        u["obstacle_place"] = extra[:, 9:].reshape(-1, 3, CANDIDATES, 2)
        return u

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        super()._initialize_episode(env_idx, options)
        self._place_obstacles(env_idx)

    # ------------------------------------------------------------------ placement
    def _rail_box(self, p: torch.Tensor, q: torch.Tensor):
        """Centre (B, 3), axes (B, 3, 3) and half sizes (3,) of the bounding box of a rail at (p, q)."""
        half = self._rail_half
        centre = p + quat_rotate(q, self._rail_box_offset.expand_as(p))
        axes = quat_to_matrix(q)  # columns: the rail's x, y, z axes in the world
        return centre, axes, half

    def _predicted_rest_pose(self, p: torch.Tensor, q: torch.Tensor) -> Pose:
        """Where a rail released at (p, q) comes to rest: a lifted, tilted rail falls flat at
        about the same place, with its length along the table projection of its y axis
        (seen within about 2 mm; CLEARANCE covers the rest)."""
        y_axis = quat_rotate(q, torch.tensor([0.0, 1.0, 0.0], device=q.device).expand_as(p))
        yaw = torch.atan2(-y_axis[:, 0], y_axis[:, 1])
        flat_q = torch.stack([torch.cos(yaw / 2), torch.zeros_like(yaw), torch.zeros_like(yaw), torch.sin(yaw / 2)], dim=1)
        rest_p = torch.cat([p[:, :2], torch.full_like(p[:, :1], geo.TABLE_TOP_Z)], dim=1)
        return Pose.create_from_pq(rest_p, flat_q)

    def _grasp_swing_poses(self, rest: Pose, site: torch.Tensor) -> list[Pose]:
        """The rail's poses as the jaws close on a post: they turn a rail lying at a yaw away
        from the world x axis further round about the site, towards +-90 deg (seen up to about
        30 deg); GRASP_SWING_DEG samples that swing (the first is the rest pose)."""
        yaw = 2 * torch.atan2(rest.q[:, 3], rest.q[:, 0])
        half_turn = torch.remainder(yaw + math.pi / 2, math.pi) - math.pi / 2  # the box repeats every 180 deg
        sign = torch.where(half_turn >= 0, 1.0, -1.0)
        poses = []
        for deg in GRASP_SWING_DEG:
            turn = sign * math.radians(deg)
            dq = torch.stack([torch.cos(turn / 2), torch.zeros_like(turn), torch.zeros_like(turn), torch.sin(turn / 2)], dim=1)
            poses.append(Pose.create_from_pq(site + quat_rotate(dq, rest.p - site), quat_mul(dq, rest.q)))
        return poses

    def _tool_points(self, tcp: torch.Tensor, wrist: torch.Tensor):
        """The tool's capsule model (jaws, then 7 cm of shaft towards the RCM): (B, N, 3), (N,)."""
        return kin.tool_capsule_points(tcp, wrist, self._shaft_samples, self._rcm)

    def _place_obstacles(self, env_idx: torch.Tensor):
        u = self._episode_uniforms
        rail_pose = self.rail.pose  # all envs; index below
        sizes, centres = self.obstacle_layout(
            u["obstacle_sides"], u["obstacle_place"], rail_pose.p[env_idx], rail_pose.q[env_idx],
            self.rail.site_offsets[self.grasp_site_idx[env_idx]], self.target.pose.p[env_idx],
            self.agent.tcp_pos[env_idx], self.agent.robot.links_map["tool_wrist_link"].pose.p[env_idx])
        self.obstacle_size[env_idx] = sizes
        self.obstacle_centre[env_idx] = centres
        # Tile each obstacle with its 8 pieces: piece centres at +-(size - piece) / 2.
        corners = _CORNERS.to(self.device)
        for k, pieces in enumerate(self.obstacle_pieces):
            offset = (sizes[:, k] / 2 - self._piece_half[k])  # (b, 3)
            for i, piece in enumerate(pieces):
                piece.set_pose(Pose.create_from_pq(centres[:, k] + corners[i] * offset))

    def obstacle_layout(self, side_draws, place_draws, rail_p, rail_q, site_offset, goal, tcp, wrist):
        """The obstacles' sizes and centres (b, 3, 3) from their uniform draws (sides (b, 3, 3),
        candidates (b, 3, CANDIDATES, 2)), the rail's pose as placed (b, 3) / (b, 4), the grasp
        site's offset in the rail frame, the goal and the tool's start (tcp and wrist, (b, 3)).
        Each obstacle takes the first of its candidates (near the carry path, or anywhere near
        p_home as a fallback) clear of the rail as it lies and swings at the grasp, of the column
        it is lowered through at the goal, of the tool at its start, at the pickup and at the
        goal, of the target sphere, of the table's edge and of the obstacles placed before it;
        one with no clear candidate is parked off the table. Pure tensor work: reads no scene."""
        b = len(rail_p)
        dev = rail_p.device
        l0 = torch.tensor(OBSTACLE_SIDES, device=dev)
        sizes = l0 + (2 * side_draws - 1) * SIDE_JITTER  # (b, 3, 3)
        rest = self._predicted_rest_pose(rail_p, rail_q)
        rail_c, _, rail_half = self._rail_box(rest.p, rest.q)
        site = rest.p + quat_rotate(rest.q, site_offset)
        # a rail lying along the x axis (no rail_orientation) is not turned by the jaws
        swing = self._grasp_swing_poses(rest, site) if "rail_orientation" in self.randomized else [rest]
        swung = [self._rail_box(pose.p, pose.q) for pose in swing]
        sweep_half = rail_half.clone()
        sweep_half[2] += 0.05
        # The tool where it starts, and pointing down at the pickup and at the placing pose.
        above = torch.tensor([0.0, 0.0, 0.0193], device=dev)
        tool_pts, tool_r = zip(*(self._tool_points(t, w) for t, w in ((tcp, wrist), (site, site + above), (goal, goal + above))))
        tool_pts, tool_r = torch.cat(tool_pts, dim=1), torch.cat(tool_r)
        # Candidates near the carry path: a fraction along it, and a sideways offset.
        start_xy, end_xy = rail_c[:, :2], goal[:, :2]
        path = end_xy - start_xy
        side = torch.stack([-path[:, 1], path[:, 0]], dim=1) / torch.linalg.norm(path, dim=1, keepdim=True).clamp_min(1e-6)
        centres = torch.tensor(PARK_POS, device=dev).expand(b, 3, 3).clone()
        placed_lo, placed_hi = [], []
        for k in range(3):
            cand = place_draws[:, k]  # (b, C, 2)
            frac = -0.1 + 1.2 * cand[..., 0]
            off = (2 * cand[..., 1] - 1) * 0.06
            xy = start_xy[:, None] + path[:, None] * frac[..., None] + side[:, None] * off[..., None]
            # The last quarter of the candidates: anywhere within 9 cm of p_home, a fallback
            # for crowded episodes (a long rail lying along a short path).
            wide = (2 * cand[:, -CANDIDATES // 4:] - 1) * 0.09 + torch.as_tensor(geo.HOME_POS[:2], dtype=xy.dtype, device=dev)
            xy = torch.cat([xy[:, : CANDIDATES - CANDIDATES // 4], wide], dim=1)
            half = sizes[:, k] / 2
            c = torch.cat([xy, half[:, None, 2:3].expand(-1, CANDIDATES, 1) + geo.TABLE_TOP_Z], dim=-1)  # (b, C, 3)
            lo, hi = c - half[:, None], c + half[:, None]
            rail_clear = TILTED_RAIL_CLEARANCE if "rail_orientation" in self.randomized else CLEARANCE
            ok = torch.ones(lo.shape[:2], dtype=torch.bool, device=dev)
            for box_c, box_axes, _ in swung:
                # the rail as it lies and swings at the grasp; placed at the target (its site
                # there) with the column above it, which it sweeps when lowered there: the box
                # grown 10 cm along the rail's up axis, centred 5 cm higher
                ok &= ~_obb_aabb_overlap(box_c, box_axes, rail_half, lo, hi, rail_clear)
                placed_c = box_c + (goal - site) + box_axes[:, :, 2] * 0.05
                ok &= ~_obb_aabb_overlap(placed_c, box_axes, sweep_half, lo, hi, rail_clear)
            ok &= (_points_to_aabb_dist(tool_pts, lo, hi) > tool_r[None, :, None] + CLEARANCE).all(dim=1)
            ok &= (_points_to_aabb_dist(goal[:, None], lo, hi)[:, 0] > CLEARANCE + geo.TARGET_RADIUS)
            in_table = (hi[..., :2].abs() < torch.as_tensor(geo.TABLE_HALF_SIZE[:2], device=dev) - 0.005).all(-1)
            ok &= in_table
            for plo, phi in zip(placed_lo, placed_hi):  # no overlap with obstacles already placed
                ok &= ((lo > phi[:, None] + CLEARANCE) | (hi < plo[:, None] - CLEARANCE)).any(-1)
            first = torch.argmax(ok.int(), dim=1)
            any_ok = ok.any(dim=1)
            chosen = c[torch.arange(b, device=dev), first]
            centres[:, k] = torch.where(any_ok[:, None], chosen, centres[:, k])
            placed_lo.append(torch.where(any_ok[:, None], chosen - half, torch.full_like(chosen, 1e3)))
            placed_hi.append(torch.where(any_ok[:, None], chosen + half, torch.full_like(chosen, 1e3)))
        return sizes, centres

    # ------------------------------------------------------------------ task
    @property
    def obstacle_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        return _box_bounds(self.obstacle_centre, self.obstacle_size)

    def travel_height(self, carrying: torch.Tensor) -> torch.Tensor:
        """(B,) tool-tip height that clears every obstacle: 8 mm above the tallest, plus the
        rail's 7.5 mm below its grasp site when carrying it."""
        top = (self.obstacle_centre[..., 2] + self.obstacle_size[..., 2] / 2).max(dim=1).values
        return top + 0.008 + carrying.float() * geo.RAIL_SITE_Z

    def obstacle_contact(self) -> torch.Tensor:
        """(B,) the tool or the rail touches an obstacle (within CONTACT_MARGIN)."""
        return self.contact_of(self._contact_inputs())

    def obstacle_offsets(self) -> torch.Tensor:
        """(B, 7, 3, 3) metres from 7 points of the tool and the rail to the nearest point of each
        obstacle (zero inside one): the tool tip, the wrist, and 5 points along the rail's length
        (ends, quarters, middle) at mid-height. What a learner needs to resolve the few millimetres
        between a carried rail and an obstacle, which the centroids in the state give only coarsely."""
        state = self._contact_inputs()  # what the collision test reads
        centre, axes, _ = self._rail_box(state["rail_pos"], state["rail_quat"])
        rail_pts = centre[:, None] + axes[:, None, :, 1] * self._rail_samples[None, :, None]  # (B, 5, 3)
        points = torch.cat([state["tcp"][:, None], state["wrist"][:, None], rail_pts], dim=1)
        lo, hi = _box_bounds(state["obstacle_centre"], state["obstacle_size"])
        return _offsets_to_aabb(points, lo, hi)

    def shield_action(self, action: torch.Tensor, margin: float, rounds: int = SHIELD_ROUNDS,
                      climb: bool = False) -> torch.Tensor:
        """A safety layer (pd_ee_delta_pos): the action (B, 4), clipped to the action box, with
        its tool motion changed as little as it can be so that no point of the tool (the
        collision test's capsule model) nor of a rail the jaws hold or push comes within `margin`
        metres of an obstacle at the next step, to first order (shield_of). With `climb`, the
        horizontal motion it takes away comes back as a rise: a push against an obstacle's
        side lifts the tool (and a held rail) until it passes over the top."""
        if self.control_mode != "pd_ee_delta_pos":
            raise ValueError(f"shield_action models pd_ee_delta_pos tool steps; the env uses {self.control_mode!r}")
        if not (math.isfinite(margin) and margin > 0):
            raise ValueError(f"shield margin must be positive metres, got {margin}")
        return self.shield_of(action, dict(self._contact_inputs(), grasped=self.is_grasped()), margin, rounds, climb)

    def shield_of(self, action: torch.Tensor, state: dict, margin: float, rounds: int = SHIELD_ROUNDS,
                  climb: bool = False) -> torch.Tensor:
        """shield_action's tensor part, from the collision test's inputs and `grasped` (B,). A
        point i at clearance d_ik from obstacle k (its distance minus its radius), in direction
        n_ik, moved by w_i * dp, keeps d_ik - w_i n_ik . dp >= margin: the tool's points move
        with the tip (w = 1) and less up the shaft, which pivots about the RCM (w = 0 there); a
        held rail moves with the tip, and so does one the jaws are about to push (SHIELD_PUSH_GAP),
        any other not at all. Each round projects dp onto the
        half-space of each env's most violated constraint; a point already within the margin is
        pushed out. With `climb`, the horizontal length the rounds took off dp is added to its
        rise and the rounds run again: the obstacles stand on the table, so rising always leads
        past a side. Not modelled: the rail swinging in the jaws as they
        close, where a pushed rail turns, and the tool's lag behind its step (the margin covers
        some of it)."""
        action = action.clamp(-1.0, 1.0)
        tool_pts, tool_r = self._tool_points(state["tcp"], state["wrist"])  # (B, T, 3), (T,)
        reach = torch.linalg.norm(self._rcm - state["tcp"], dim=-1, keepdim=True).clamp_min(1e-6)
        tool_w = (torch.linalg.norm(self._rcm - tool_pts, dim=-1) / reach).clamp(0.0, 1.0)
        centre, axes, _ = self._rail_box(state["rail_pos"], state["rail_quat"])
        rail_pts = centre[:, None] + (axes[:, None] @ self._rail_surface[None, :, :, None])[..., 0]  # (B, R, 3)
        # the jaws carry a held rail, and push one they touch (or nearly: within a step) along
        local = ((tool_pts[:, :6] - centre[:, None])[..., None, :] @ axes[:, None])[..., 0, :]  # jaw points, rail frame
        jaw_gap = torch.linalg.norm((local.abs() - self._rail_half).clamp_min(0.0), dim=-1) - tool_r[:6]
        moves_rail = state["grasped"] | (jaw_gap.amin(dim=1) < SHIELD_PUSH_GAP)
        rail_w = moves_rail.to(tool_w)[:, None].expand(-1, rail_pts.shape[1])
        points = torch.cat([tool_pts, rail_pts], dim=1)
        radii = torch.cat([tool_r, torch.zeros(rail_pts.shape[1], dtype=tool_r.dtype, device=tool_r.device)])
        weight = torch.cat([tool_w, rail_w], dim=1)[:, :, None]  # (B, P, 1)
        lo, hi = _box_bounds(state["obstacle_centre"], state["obstacle_size"])
        offset = _offsets_to_aabb(points, lo, hi)
        dist = torch.linalg.norm(offset, dim=-1)  # (B, P, K)
        slack = dist - radii[None, :, None] - margin  # how far each pair may close
        moving = (weight > 0.05) & (dist > 1e-9)  # a point inside an obstacle has no direction
        normal = (offset / dist[..., None].clamp_min(1e-9) * weight[..., None]).flatten(1, 2)  # w_i n_ik, (B, P*K, 3)
        slack = torch.where(moving, slack, torch.full_like(slack, math.inf)).flatten(1)
        wanted = action[:, :3] * self.step_size
        dp = self._project_step(wanted, normal, slack, rounds)
        if climb:
            blocked = torch.linalg.norm((wanted - dp)[:, :2], dim=-1)
            rise = torch.minimum(dp[:, 2] + blocked, torch.full_like(blocked, self.step_size))  # within the action box
            dp = self._project_step(torch.cat([dp[:, :2], torch.maximum(dp[:, 2], rise)[:, None]], dim=1),
                                    normal, slack, rounds)
        return torch.cat([(dp / self.step_size).clamp(-1.0, 1.0), action[:, 3:]], dim=1)

    @staticmethod
    def _project_step(dp: torch.Tensor, normal: torch.Tensor, slack: torch.Tensor, rounds: int) -> torch.Tensor:
        """Each round projects the steps dp (B, 3) onto the half-space n . dp <= slack of each
        env's most violated constraint (normal (B, C, 3), slack (B, C))."""
        for _ in range(rounds):
            violation = (normal * dp[:, None]).sum(-1) - slack  # (B, C)
            worst = violation.argmax(dim=1, keepdim=True)
            v = violation.gather(1, worst)[:, 0]
            n = normal.gather(1, worst[..., None].expand(-1, -1, 3))[:, 0]
            dp = dp - torch.where(v > 0, v / (n * n).sum(-1).clamp_min(1e-9), torch.zeros_like(v))[:, None] * n
        return dp

    def _contact_inputs(self) -> dict:
        rail = self.rail.pose
        return dict(tcp=self.agent.tcp_pos, wrist=self.agent.robot.links_map["tool_wrist_link"].pose.p,
                    rail_pos=rail.p, rail_quat=rail.q, obstacle_centre=self.obstacle_centre, obstacle_size=self.obstacle_size)

    def contact_of(self, state: dict) -> torch.Tensor:
        """obstacle_contact()'s tensor part, from the tool (tcp, wrist), the rail's pose and the
        obstacles' centres and sizes."""
        lo, hi = _box_bounds(state["obstacle_centre"], state["obstacle_size"])
        pts, radii = self._tool_points(state["tcp"], state["wrist"])
        tool_hit = (_points_to_aabb_dist(pts, lo, hi) <= radii[None, :, None] + CONTACT_MARGIN).any(dim=(1, 2))
        c, axes, half = self._rail_box(state["rail_pos"], state["rail_quat"])
        rail_hit = _obb_aabb_overlap(c, axes, half, lo, hi, CONTACT_MARGIN).any(dim=1)
        return tool_hit | rail_hit

    def goal_conditions(self, info: dict) -> dict:
        return dict(super().goal_conditions(info), no_collision=~info["collision"])

    def evaluation_inputs(self) -> dict:
        return dict(super().evaluation_inputs(), **self._contact_inputs())

    def judge(self, state: dict) -> dict:
        info = super().judge(state)
        collision = self.contact_of(state)
        info.update(collision=collision, fail=info["fail"] | collision)
        info["success"] = info["success"] & ~collision
        return info

    def _get_obs_extra(self, info: dict):
        obs = super()._get_obs_extra(info)
        obs["obstacle_centroid"] = self.normalize_pos(self.obstacle_centre).reshape(self.num_envs, -1)
        obs["obstacle_volume"] = self.obstacle_size.prod(dim=-1) / self.workspace_half_size ** 3
        return obs

    def compute_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        reward = super().compute_dense_reward(obs, action, info)
        return torch.where(info["collision"], torch.zeros_like(reward), reward)

    def _get_task_state(self) -> dict:
        state = super()._get_task_state()
        state.update(obstacle_centre=self.obstacle_centre.reshape(self.num_envs, -1),
                     obstacle_size=self.obstacle_size.reshape(self.num_envs, -1))
        return state

    def _set_task_state(self, task: dict, env_idx) -> None:
        super()._set_task_state(task, env_idx)
        if "obstacle_centre" in task:
            self.obstacle_centre[env_idx] = task["obstacle_centre"].reshape(-1, 3, 3).to(self.obstacle_centre)
            self.obstacle_size[env_idx] = task["obstacle_size"].reshape(-1, 3, 3).to(self.obstacle_size)
