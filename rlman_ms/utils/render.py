"""Keeping SAPIEN's renderer alive while envs come and go.

SAPIEN frees its renderer with the last render system, and the first frame of the next env then
builds it again: 15-30 s on Mesa's lavapipe (2 CPU cores, measured). Code that makes rendering envs
one after another (a test suite, a showcase of every task, an evaluation and its videos) holds one
render system for as long as it runs.
"""
from __future__ import annotations

from contextlib import contextmanager


@contextmanager
def renderer_held(sim_backend: str = "physx_cpu", render_backend: str = "gpu"):
    """Hold a render system on the device ManiSkill renders with for these backends (by default the
    GPU, or the CPU where there is none) for the block; yields it, or None where nothing can render
    (envs that need a renderer then raise their own error)."""
    import sapien.render
    from mani_skill.envs.utils.system.backend import parse_sim_and_render_backend

    device = parse_sim_and_render_backend(sim_backend, render_backend).render_device
    try:
        held = sapien.render.RenderSystem(device) if device is not None else None
    except RuntimeError:
        held = None
    yield held
