import os

import gymnasium as gym
import numpy as np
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
    """Move straight at the goal, saturating at the step size."""
    u = env.unwrapped
    delta = (u.goal_pos - u.agent.tcp_pos) / u.step_size * gain
    a = torch.cat([delta.clamp(-1, 1), torch.full((delta.shape[0], 1), jaw)], dim=1)
    return a


@pytest.fixture(autouse=True)
def _torch_threads():
    torch.set_num_threads(1)
    yield
