"""Feature extractors of the baselines' networks (Stable-Baselines3 BaseFeaturesExtractor): the
goal-conditioned policies' GoalFeatures and the image policies' KeypointFeatures."""
from __future__ import annotations

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

from rlman_ms.learning import FINE_SCALE


class GoalFeatures(BaseFeaturesExtractor):
    """Features of goal observations (MultiInputPolicy): the goal points enter the networks in
    workspace units, (p - p_home) / omega, with a fixed scale, followed by the offset desired -
    achieved on a fine scale, tanh(offset / fine_scale). The fine term is what lets a policy
    resolve millimetres: success is a 3 mm ball in a 5 cm workspace, where the coarse coordinates
    differ by 0.06. Both terms are functions of the goals alone, so HER's relabelled goals get
    consistent features. A running normaliser (VecNormalize) must not see the goals: desired goals
    of a task can be nearly constant in some coordinate (the rail's sites all lie at one height),
    and HER's relabelled goals would then be blown up by a tiny running std."""

    def __init__(self, observation_space: gym.spaces.Dict, center=(0.0, 0.0, 0.0), scale: float = 1.0,
                 fine_scale: float | None = None):
        dim = sum(int(np.prod(observation_space[k].shape)) for k in ("observation", "achieved_goal", "desired_goal"))
        super().__init__(observation_space, features_dim=dim + (3 if fine_scale else 0))
        self.register_buffer("center", torch.as_tensor(center, dtype=torch.float32))
        self.scale = float(scale)
        self.fine_scale = float(fine_scale) if fine_scale else None
        self.flatten = nn.Flatten()

    def _goal(self, g):
        return torch.cat([(g[:, :3] - self.center) / self.scale, g[:, 3:]], dim=1)

    def forward(self, obs):
        achieved, desired = obs["achieved_goal"], obs["desired_goal"]
        parts = [self.flatten(obs["observation"]), self._goal(achieved), self._goal(desired)]
        if self.fine_scale:
            parts.append(torch.tanh((desired[:, :3] - achieved[:, :3]) / self.fine_scale))
        return torch.cat(parts, dim=1)


def goal_policy_kwargs(env: gym.Env, fine_scale: float | None = FINE_SCALE, **kwargs) -> dict:
    """policy_kwargs that put GoalFeatures (centred on env's p_home, scaled by its omega; the
    goal offset on fine_scale metres, None to leave it out) in front of SB3's networks."""
    u = env.unwrapped
    center = [float(v) for v in u._home_pos.cpu().numpy().reshape(-1)[:3]]
    return dict(features_extractor_class=GoalFeatures,
                features_extractor_kwargs=dict(center=center, scale=float(u.workspace_half_size), fine_scale=fine_scale),
                **kwargs)


class KeypointFeatures(BaseFeaturesExtractor):
    """Features of grey camera frames (C views, C x H x W): a small convolutional net applied to
    each view alone, then a spatial softmax per feature map that turns each map into the image
    coordinates of where it responds most (its expected x and y over the map; Levine et al. 2016).
    A reach policy needs where the tool tip and the 5 mm target are, which the coordinates give
    directly: SB3's NatureCNN, whose stride-4 first layer and dense head must learn positions from
    a 2-3 pixel target, stayed at chance where this one learned the offset (results/REPORT.md)."""

    def __init__(self, observation_space: gym.spaces.Box, keypoints: int = 16, aux_dim: int = 0, map_stride: int = 1):
        """map_stride: the second convolution's stride. 1 gives feature maps at half the frame's
        resolution (32 x 32 from 64 x 64), 2 at a quarter (16 x 16), for about a quarter of the
        compute per frame (docs/benchmarks.md, "Where an image DQN step's time goes")."""
        if map_stride not in (1, 2):
            raise ValueError(f"map_stride must be 1 or 2, got {map_stride!r}")
        views = int(observation_space.shape[0])  # channels first: SB3 transposes image spaces
        super().__init__(observation_space, features_dim=views * 2 * keypoints)
        self.views, self.keypoints = views, int(keypoints)
        # an optional linear read-out of the features, trained (dqn_image's aux_weight) to predict a
        # training-time quantity such as the tool-to-target offset; unused in forward
        self.aux_head = nn.Linear(self.features_dim, aux_dim) if aux_dim else None
        self.conv = nn.Sequential(
            nn.Conv2d(1, 16, 5, stride=2, padding=2), nn.ReLU(),
            nn.Conv2d(16, 32, 3, stride=map_stride, padding=1), nn.ReLU(),
            nn.Conv2d(32, self.keypoints, 3, padding=1),
        )
        self.log_temperature = nn.Parameter(torch.zeros(1))  # a learned sharpness of the softmax

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        batch, views, height, width = frames.shape
        maps = self.conv(frames.reshape(batch * views, 1, height, width))
        h, w = maps.shape[-2:]
        log_weights = torch.log_softmax(maps.flatten(2) / self.log_temperature.exp(), dim=-1)
        # kept for a training-time loss on the maps themselves (dqn_image's pixels aux part)
        self.last_log_weights = log_weights.reshape(batch, views, self.keypoints, h, w)
        weights = log_weights.exp().reshape(-1, self.keypoints, h, w)
        xs = torch.linspace(-1.0, 1.0, w, device=frames.device, dtype=frames.dtype)
        ys = torch.linspace(-1.0, 1.0, h, device=frames.device, dtype=frames.dtype)
        kx = (weights.sum(dim=2) * xs).sum(dim=-1)
        ky = (weights.sum(dim=3) * ys).sum(dim=-1)
        return torch.cat([kx, ky], dim=1).reshape(batch, views * 2 * self.keypoints)


def image_policy_kwargs(cnn: str, **keypoint_kwargs) -> dict:
    """policy_kwargs for an image encoder: "nature" (SB3's NatureCNN, its default) or "keypoints"
    (KeypointFeatures, with keypoint_kwargs such as map_stride)."""
    if cnn != "keypoints":
        return {}
    return dict(features_extractor_class=KeypointFeatures, features_extractor_kwargs=dict(keypoint_kwargs))


def time_keypoint_updates(batch: int = 64, views: int = 2, size: int = 64, repeats: int = 10, threads: int = 1) -> list[dict]:
    """ms per DQN-update equivalent of KeypointFeatures (forward and backward of a batch, and a
    no-grad forward of another for the target network) and per single-frame forward, for each
    map_stride: the encoder's share of an image DQN step (docs/benchmarks.md)."""
    space = gym.spaces.Box(0, 255, (views, size, size), dtype=np.uint8)
    frames = torch.rand(batch, views, size, size)
    threads_before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return [_time_encoder(KeypointFeatures(space, aux_dim=9, map_stride=stride), stride, frames, repeats) for stride in (1, 2)]
    finally:
        torch.set_num_threads(threads_before)


def _time_encoder(encoder: KeypointFeatures, stride: int, frames: torch.Tensor, repeats: int) -> dict:
    import time

    encoder(frames).sum().backward()  # warm-up
    start = time.perf_counter()
    for _ in range(repeats):
        encoder(frames).sum().backward()
        with torch.no_grad():
            encoder(frames)
    update_ms = (time.perf_counter() - start) / repeats * 1000
    with torch.no_grad():
        start = time.perf_counter()
        for _ in range(5 * repeats):
            encoder(frames[:1])
        frame_ms = (time.perf_counter() - start) / (5 * repeats) * 1000
    return dict(map_stride=stride, maps=tuple(encoder.last_log_weights.shape[-2:]), update_ms=round(update_ms, 1),
                frame_ms=round(frame_ms, 2))


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(prog="python -m baselines.features",
                                     description="time KeypointFeatures per DQN update and per frame, at each map_stride")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    for row in time_keypoint_updates(args.batch, repeats=args.repeats, threads=args.threads):
        print(f"map_stride {row['map_stride']} ({row['maps'][0]} x {row['maps'][1]} maps): {row['update_ms']} ms per update "
              f"(batch {args.batch}: forward + backward + target forward), {row['frame_ms']} ms per frame")
