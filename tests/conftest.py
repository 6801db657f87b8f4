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


def into_obstacle_action(u):
    """(1, 4) pd_ee_delta_pos action that takes the tool over the tallest obstacle of an
    obstacles env (unwrapped, one env), then 4 mm down into its top face."""
    k = int(torch.argmax(u.obstacle_size[0, :, 2]))
    goal = u.obstacle_centre[0, k].clone()
    goal[2] = goal[2] + u.obstacle_size[0, k, 2] / 2 - 0.004
    above = goal.clone()
    above[2] = max(goal[2].item() + 0.02, u.agent.tcp_pos[0, 2].item())
    target = above if torch.linalg.norm((u.agent.tcp_pos[0] - goal)[:2]) > 0.002 else goal
    delta = ((target - u.agent.tcp_pos[0]) / u.step_size).clamp(-1, 1)
    return torch.cat([delta, torch.ones(1)])[None]


@pytest.fixture(scope="session", autouse=True)
def _renderer_kept_alive():
    """Without it every rendering test would rebuild SAPIEN's renderer (15-30 s on lavapipe) once
    the previous test's envs are gone (rlman_ms.utils.render)."""
    from rlman_ms.utils.render import renderer_held

    with renderer_held() as held:
        yield held


@pytest.fixture(scope="session")
def kidney_horizon_demo(tmp_path_factory):
    """One kidney demo held to the step limit (seed 0, generate --hold-to-horizon), shared by the
    demo and the baselines tests (a 200-step expert episode is the slow part)."""
    from rlman_ms.demos.generate import generate

    out = tmp_path_factory.mktemp("kidney_horizon")
    assert generate("RlmanRetrieveRailKidney-v1", 1, out, seed=0, hold_to_horizon=True)["kept"] == 1
    return out / "trajectory.h5"


@pytest.fixture(autouse=True)
def _torch_threads():
    torch.set_num_threads(1)
    yield


def rail_contact_depth(u) -> float:
    """Deepest overlap (m) of the rail with anything but the jaws, from PhysX's contact points
    (CPU sim, one env): how far the rail has sunk into the table, the kidney, an obstacle or
    the tool's shaft and wrist."""
    rail = u.rail.actor._bodies[0]
    jaws = {b for link in u.agent.jaw_links for b in link._bodies}
    depth = 0.0
    for contact in u.scene.px.get_contacts():
        if rail not in contact.bodies:
            continue
        other = contact.bodies[1] if contact.bodies[0] is rail else contact.bodies[0]
        if other in jaws:
            continue
        depth = max([depth] + [-p.separation for p in contact.points])
    return depth


def grasp_with_expert(env, max_steps=80) -> bool:
    """Run the task's scripted grasp (PickPlaceExpert's approach and close; the kidney expert's
    for RlmanRetrieveRailKidney-v1) until the rail is grasped at the episode's site."""
    from rlman_ms.experts import KidneyExpert, PickPlaceExpert

    u = env.unwrapped
    expert = KidneyExpert() if u.control_mode == "pd_ee_delta_pose" else PickPlaceExpert(carry=False)
    for _ in range(max_steps):
        if bool(u.is_grasped()[0]) and torch.linalg.norm(u.grasp_site_pos - u.agent.tcp_pos).item() < 0.004:
            return True
        env.step(expert(env))
    return False
