"""Scripted experts, batched over num_envs, acting in each task's default control mode.

Each expert is a callable: expert(env) -> action tensor (num_envs, action_dim), computed from
the env's current state (errors, not timers)."""
from __future__ import annotations

import torch


def straight_step(delta_pos: torch.Tensor, step_size: float) -> torch.Tensor:
    """A position action along delta_pos, scaled to fit the [-1, 1] box (direction kept)."""
    a = delta_pos / step_size
    return a / a.abs().max(dim=1, keepdim=True).values.clamp_min(1.0)


class ReachExpert:
    """Moves the tool tip straight at env.goal_pos with the jaws open (pd_ee_delta_pos)."""

    def __call__(self, env) -> torch.Tensor:
        u = env.unwrapped
        if u.control_mode != "pd_ee_delta_pos":
            raise ValueError(f"ReachExpert acts in pd_ee_delta_pos, the env uses {u.control_mode!r}")
        arm = straight_step(u.goal_pos - u.agent.tcp_pos, u.step_size)
        return torch.cat([arm, torch.ones(arm.shape[0], 1, device=arm.device)], dim=1)


class PickPlaceExpert:
    """Approach above the episode's grasp site, descend with the jaws open, close, then carry
    the site to the goal (PickPlaceRail) or lift it (PickRail). Each step's phase follows from
    the current errors, so a lost grasp is simply retried."""

    hover = 0.012  # approach height above the site: clears the rail's posts and spine
    lateral_tol = 0.0008
    close_tol = 0.0008
    lift = 0.02

    def __init__(self, carry: bool):
        self.carry = carry

    def __call__(self, env) -> torch.Tensor:
        u = env.unwrapped
        if u.control_mode != "pd_ee_delta_pos":
            raise ValueError(f"PickPlaceExpert acts in pd_ee_delta_pos, the env uses {u.control_mode!r}")
        tcp, site = u.agent.tcp_pos, u.grasp_site_pos
        grasped = u.is_grasped() & (torch.linalg.norm(site - tcp, dim=1) < 0.004)
        to_site = site - tcp
        lateral = torch.linalg.norm(to_site[:, :2], dim=1)
        hover = site + torch.tensor([0.0, 0.0, self.hover], device=site.device)
        # Below the hover height and off to the side: rise first, then cross, then descend.
        rise = torch.cat([tcp[:, :2], hover[:, 2:]], dim=1)
        low = tcp[:, 2] < hover[:, 2] - 0.002
        approach_goal = torch.where((low & (lateral > 0.003))[:, None], rise, hover)
        approach_goal = torch.where((lateral <= self.lateral_tol * 2)[:, None], site, approach_goal)
        near = torch.linalg.norm(to_site, dim=1) <= self.close_tol
        if self.carry:
            carry_delta = u.goal_pos - site
        else:
            carry_delta = torch.zeros_like(site)
            carry_delta[:, 2] = self.lift
        delta = torch.where(grasped[:, None], carry_delta, approach_goal - tcp)
        delta = torch.where((near & ~grasped)[:, None], torch.zeros_like(delta), delta)
        arm = straight_step(delta, u.step_size)
        jaw = torch.where(grasped | near, -1.0, 1.0)[:, None]
        return torch.cat([arm, jaw], dim=1)


EXPERTS = {
    "RlmanReachTarget-v1": ReachExpert,
    "RlmanReachRail-v1": ReachExpert,
    "RlmanPickRail-v1": lambda: PickPlaceExpert(carry=False),
    "RlmanPickPlaceRail-v1": lambda: PickPlaceExpert(carry=True),
}


def make_expert(env_id: str):
    if env_id not in EXPERTS:
        raise ValueError(f"no scripted expert for {env_id!r}; experts exist for {sorted(EXPERTS)}")
    return EXPERTS[env_id]()
