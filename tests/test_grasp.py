"""Grasping the rail in both modes: hold during a carry, no grasp away from the rail, release."""
import math

import pytest
import torch

from rlman_ms import geometry as geo
from rlman_ms.experts import PickPlaceExpert
from rlman_ms.utils.quat import quat_conj, quat_mul, quat_rotate
from conftest import make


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
