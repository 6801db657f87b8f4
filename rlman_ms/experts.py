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


EXPERTS = {
    "RlmanReachTarget-v1": ReachExpert,
    "RlmanReachRail-v1": ReachExpert,
}


def make_expert(env_id: str):
    if env_id not in EXPERTS:
        raise ValueError(f"no scripted expert for {env_id!r}; experts exist for {sorted(EXPERTS)}")
    return EXPERTS[env_id]()
