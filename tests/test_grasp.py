"""Grasping the rail in both modes: hold during a carry, no grasp away from the rail, release."""
import math
import os

import pytest
import torch

from rlman_ms import geometry as geo
from rlman_ms.experts import PickPlaceExpert
from rlman_ms.utils.quat import quat_conj, quat_mul, quat_rotate
from conftest import grasp_with_expert, make, rail_contact_depth


def rel_pose(u):
    tcp, rail = u.agent.tcp.pose, u.rail.pose
    inv = quat_conj(tcp.q)
    return quat_rotate(inv, rail.p - tcp.p)[0], quat_mul(inv, rail.q)[0]


def angle_between(q1, q2):
    d = quat_mul(quat_conj(q1[None]), q2[None])[0]
    return math.degrees(2 * math.acos(min(1.0, abs(d[0].item()))))


def grasp(env):
    expert = PickPlaceExpert(carry=False)
    u = env.unwrapped
    for _ in range(60):
        if bool(u.is_grasped()[0]) and torch.linalg.norm(u.grasp_site_pos - u.agent.tcp_pos).item() < 0.004:
            return True
        env.step(expert(env))
    return False


@pytest.mark.parametrize("grasp_mode", ["attach", "physical"])
def test_grasp_lift_carry_keeps_rail_pose_relative_to_jaws(grasp_mode):
    env = make("RlmanPickPlaceRail-v1", grasp_mode=grasp_mode, randomization=["rail_pos", "target"])
    u = env.unwrapped
    worst_mm, worst_deg = [], []
    for seed in range(3):
        env.reset(seed=seed)
        assert grasp(env)
        for _ in range(3):  # let the closing jaws settle on the post
            env.step(torch.tensor([[0.0, 0.0, 0.0, -1.0]]))
        p0, q0 = rel_pose(u)
        start = u.agent.tcp_pos.clone()
        dev_mm, dev_deg = 0.0, 0.0
        moves = [[0, 0, 1.0]] * 4 + [[1.0, 0, 0]] * 10  # lift 2 cm, carry 5 cm sideways
        for m in moves:
            env.step(torch.tensor([[*m, -1.0]]))
            p, q = rel_pose(u)
            dev_mm = max(dev_mm, (p - p0).norm().item() * 1e3)
            dev_deg = max(dev_deg, angle_between(q0, q))
            assert bool(u.is_grasped()[0])
        travelled = (u.agent.tcp_pos - start)[0]
        assert travelled[0].item() > 0.045 and travelled[2].item() > 0.018
        worst_mm.append(dev_mm)
        worst_deg.append(dev_deg)
    env.close()
    print(f"{grasp_mode}: rail pose relative to the jaws over a 2 cm lift + 5 cm carry: "
          f"worst {max(worst_mm):.3f} mm, {max(worst_deg):.3f} deg")
    assert max(worst_mm) < 1.0 and max(worst_deg) < 2.0


@pytest.mark.parametrize("grasp_mode", ["attach", "physical"])
def test_closed_jaw_away_from_the_rail_grasps_nothing(grasp_mode):
    env = make("RlmanPickRail-v1", grasp_mode=grasp_mode)
    u = env.unwrapped
    env.reset(seed=0)
    for _ in range(5):  # close at p_home, 5 cm above the table
        _, _, _, _, info = env.step(torch.tensor([[0.0, 0.0, 0.0, -1.0]]))
        assert not info["is_grasped"].item()
    # closed jaws put down beside the rail, 8 mm off its side
    env.reset(seed=0)
    side = u.rail.pose.p.clone()
    side[:, 0] += geo.RAIL_WIDTH / 2 + 0.008
    side[:, 2] = 0.008
    for _ in range(40):
        delta = ((side - u.agent.tcp_pos) / u.step_size).clamp(-1, 1)
        _, _, _, _, info = env.step(torch.cat([delta, -torch.ones(1, 1)], dim=1))
        assert not info["is_grasped"].item()
    assert torch.linalg.norm(side - u.agent.tcp_pos).item() < 0.002


@pytest.mark.parametrize("grasp_mode", ["attach", "physical"])
def test_released_rail_comes_to_rest_on_the_table(grasp_mode):
    env = make("RlmanPickRail-v1", grasp_mode=grasp_mode)
    u = env.unwrapped
    env.reset(seed=1)
    assert grasp(env)
    for _ in range(6):
        env.step(torch.tensor([[0.0, 0.0, 1.0, -1.0]]))  # lift 3 cm
    assert u.rail.pose.p[0, 2].item() > 0.02
    worst_pen = 0.0
    for t in range(60):
        _, _, _, _, info = env.step(torch.tensor([[0.0, 0.0, 0.0, 1.0]]))  # open: release
        lowest = u.rail.pose.p[:, 2] - u.rail.rest_height(u.rail.pose.q, clearance=0.0)
        if t >= 10:  # once landed (a falling end can dip in for one 5 ms substep at impact)
            worst_pen = max(worst_pen, -lowest.item())
    assert not info["is_grasped"].item()
    assert u.rail.pose.p[0, 2].abs().item() < 1e-3 and u.rail.tilt_deg().item() < 1.0
    assert torch.linalg.norm(u.rail.actor.get_linear_velocity()).item() < 1e-3
    assert worst_pen < 5e-4


PRESS_SEEDS = int(os.environ.get("RLMAN_PRESS_SEEDS", "3"))


def _press_plan(u):
    """(name, steps, direction) phases that push the grasped rail into what the task has under
    it: the table straight down (every task); the kidney and the tallest obstacle from above."""
    plan = [("down onto the table", 12, lambda: torch.tensor([0.0, 0.0, -1.0]))]
    if hasattr(u, "kidney"):
        over = lambda: u.kidney.pose.p[0]
    elif hasattr(u, "obstacle_size"):
        over = lambda: u.obstacle_centre[0, int(torch.argmax(u.obstacle_size[0, :, 2]))]
    else:
        return plan

    def across():
        goal = over().clone()
        goal[2] = 0.06  # above everything
        return ((goal - u.agent.tcp_pos[0]) / u.step_size).clamp(-1, 1)

    return [("lift", 6, lambda: torch.tensor([0.0, 0.0, 1.0])), ("across", 16, across), ("down onto it", 16, lambda: torch.tensor([0.0, 0.0, -1.0]))]


@pytest.mark.parametrize("grasp_mode", ["attach", "physical"])
@pytest.mark.parametrize("env_id", ["RlmanPickRail-v1", "RlmanPickPlaceRail-v1", "RlmanRetrieveRailKidney-v1", "RlmanPickPlaceRailObstacles-v1"])
def test_a_held_rail_pressed_into_the_scene_stops_or_slips_and_is_never_thrown(env_id, grasp_mode):
    """Grasped by the expert, then pushed at full speed into the table (and the kidney, the
    obstacles): the rail collides like any body. The tool is stopped or the rail slips out of
    the jaws; no step moves the tool tip more than 1.5 commanded step lengths, and the rail
    never sinks 0.5 mm into anything, as long as the episode runs (touching an obstacle ends it:
    a fail)."""
    env = make(env_id, grasp_mode=grasp_mode)
    u = env.unwrapped
    dim = env.action_space.shape[-1]
    worst_move, worst_depth, ended = 0.0, 0.0, 0
    for seed in range(PRESS_SEEDS):
        env.reset(seed=seed)
        assert grasp_with_expert(env)
        failed = False
        for _, steps, direction in _press_plan(u):
            for _ in range(0 if failed else steps):
                action = torch.zeros(1, dim)
                action[0, :3] = direction()
                action[0, -1] = -1.0  # jaws kept closed
                before = u.agent.tcp_pos.clone()
                _, _, _, _, info = env.step(action)
                # a step length: sigma times the action's length, at least sigma (a short step
                # right after a full one still carries some of the tool's lag)
                step_length = max(torch.linalg.norm(action[0, :3]).item(), 1.0) * u.step_size
                worst_move = max(worst_move, torch.linalg.norm(u.agent.tcp_pos - before).item() / step_length)
                worst_depth = max(worst_depth, rail_contact_depth(u))
                assert torch.isfinite(u.rail.pose.raw_pose).all()
                failed = bool(info["fail"][0])
                if failed:
                    break
        assert not bool(u._rail_off_table()[0])
        ended += failed
    env.close()
    # pressed onto an obstacle, the rail (or the tool) touches it and the episode fails
    assert ended == (PRESS_SEEDS if hasattr(u, "obstacle_size") else 0)
    print(f"{env_id} {grasp_mode}: worst tool step {worst_move:.2f} step lengths, rail overlap {worst_depth * 1e3:.3f} mm")
    assert worst_move <= 1.5
    assert worst_depth < 5e-4
