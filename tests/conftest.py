import gymnasium as gym
import pytest
import torch

import rlman_ms  # noqa: F401  registers the agent and tasks

REACH_IDS = ("RlmanReachTarget-v1", "RlmanReachRail-v1")


def make(env_id, **kwargs):
    kwargs.setdefault("obs_mode", "state")
    if not any(m in kwargs["obs_mode"] for m in ("rgb", "depth", "segmentation", "pointcloud", "sensor_data")):
        kwargs.setdefault("render_backend", "none")
    return gym.make(env_id, **kwargs)


def goal_action(env, gain=1.0, jaw=1.0):
    """Move straight at the goal: the step along the line to it, scaled to fit the action box."""
    u = env.unwrapped
    delta = (u.goal_pos - u.agent.tcp_pos) / u.step_size * gain
    delta = delta / delta.abs().max(dim=1, keepdim=True).values.clamp_min(1.0)
    return torch.cat([delta, torch.full((delta.shape[0], 1), jaw)], dim=1)


@pytest.fixture(autouse=True)
def _torch_threads():
    torch.set_num_threads(1)
    yield
