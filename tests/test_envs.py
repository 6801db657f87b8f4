"""The reach tasks as a user meets them: gym.make, obs modes, rewards, success, options,
determinism, the resting rail and bad input."""
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper
from rlman_ms import geometry as geo
from conftest import REACH_IDS, goal_action, make


@pytest.mark.parametrize("env_id", REACH_IDS)
def test_gymnasium_env_checker_passes(env_id):
    env = CPUGymWrapper(make(env_id))
    # The close check re-makes the env from env.spec, which ManiSkill's TimeLimitWrapper does
    # not support (not a RecordConstructorArgs); closing and re-making is tested below instead.
    check_env(env, skip_render_check=True, skip_close_check=True)
    env.close()
    env.close()  # closing twice is harmless
    again = CPUGymWrapper(make(env_id))
    again.reset(seed=0)
    again.close()


@pytest.mark.parametrize("env_id", REACH_IDS)
@pytest.mark.parametrize("obs_mode", ["state", "state_dict", "rgb", "depth", "segmentation", "rgbd", "pointcloud", "sensor_data"])
def test_obs_modes(env_id, obs_mode):
    env = make(env_id, obs_mode=obs_mode)
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    if obs_mode == "state":
        assert obs.shape[0] == 1 and torch.isfinite(obs).all()
    elif obs_mode == "state_dict":
        assert {"agent", "extra"} <= set(obs) and "tcp_pos" in obs["extra"]
    elif obs_mode == "pointcloud":
        assert obs["pointcloud"]["xyzw"].shape[-1] == 4
    else:
        cam = obs["sensor_data"]["endoscope"]
        key = {"rgbd": "rgb", "sensor_data": next(iter(cam))}.get(obs_mode, obs_mode)
        assert cam[key].shape[1:3] == (geo.ENDOSCOPE_HEIGHT, geo.ENDOSCOPE_WIDTH)
        if key == "rgb":
            assert cam["rgb"].float().std() > 1.0  # an image, not a blank frame
    env.close()


def test_state_dict_matches_flat_state():
    flat = make("RlmanReachRail-v1", obs_mode="state")
    named = make("RlmanReachRail-v1", obs_mode="state_dict")
    a, _ = flat.reset(seed=3)
    b, _ = named.reset(seed=3)
    from mani_skill.utils.common import flatten_state_dict

    assert torch.allclose(a, flatten_state_dict(b, use_torch=True), atol=1e-6)


@pytest.mark.parametrize("env_id", REACH_IDS)
def test_scripted_reach_succeeds_on_50_seeds_and_zero_actions_never(env_id):
    # ReachRail: its default (random site and rail position, tool from p_home above the rail).
    randomization = ["tool_pos", "target"] if "Target" in env_id else None
    env = make(env_id, randomization=randomization)
    solved, idle_solved, steps = 0, 0, []
    for seed in range(50):
        env.reset(seed=seed)
        for t in range(100):
            _, _, term, trunc, info = env.step(goal_action(env))
            if info["success"].item():
                solved += 1
                steps.append(t + 1)
                break
        env.reset(seed=seed)
        for t in range(30):  # zero actions hold the tool: 30 steps show any drift into the goal
            _, _, _, _, info = env.step(torch.zeros(1, 4))
            idle_solved += int(info["success"].item())
    env.close()
    print(f"{env_id}: scripted reach {solved}/50, mean {np.mean(steps):.1f} steps; zero actions {idle_solved}")
    assert solved == 50
    assert idle_solved == 0


@pytest.mark.parametrize("env_id", REACH_IDS)
def test_rewards(env_id):
    env = make(env_id, reward_mode="sparse")
    env.reset(seed=0)
    _, r, *_ = env.step(torch.zeros(1, 4))
    assert r.item() == -1.0
    for _ in range(100):
        _, r, term, _, info = env.step(goal_action(env))
        if info["success"].item():
            break
    assert info["success"].item() and r.item() == 0.0 and term.item()
    for mode, lo, hi in (("dense", -np.inf, 0.0), ("normalized_dense", 0.0, 1.0)):
        env = make(env_id, reward_mode=mode)
        env.reset(seed=1)
        rewards = []
        for _ in range(30):
            _, r, *_ = env.step(goal_action(env, gain=0.3))
            rewards.append(r.item())
        assert lo <= min(rewards) and max(rewards) <= hi
        assert rewards[-1] > rewards[0]  # getting closer pays
        env.close()


def test_reach_rail_requires_perpendicular_tool():
    env = make("RlmanReachRail-v1", control_mode="pd_ee_delta_pose")
    env.reset(seed=0)
    u = env.unwrapped
    # tilt the tool by ~20 deg, then bring the tip onto the site keeping that tilt
    for _ in range(4):
        env.step(torch.tensor([[0, 0, 0, 1.0, 0, 0, 1.0]]))
    assert u.tool_tilt_deg.item() > 15
    for _ in range(100):
        delta = ((u.goal_pos - u.agent.tcp_pos) / u.step_size).clamp(-1, 1)
        _, _, _, _, info = env.step(torch.cat([delta, torch.zeros(1, 3), torch.ones(1, 1)], dim=1))
    assert info["tool_to_goal_dist"].item() < u.success_threshold
    assert not info["success"].item()


@pytest.mark.parametrize("env_id", REACH_IDS)
def test_same_seed_same_episode(env_id):
    def rollout():
        env = make(env_id, randomization="E6" if "Rail" in env_id else ["tool_pos", "target"])
        obs = [env.reset(seed=123)[0]]
        g = torch.Generator().manual_seed(0)
        for _ in range(20):
            obs.append(env.step(torch.rand(1, 4, generator=g) * 2 - 1)[0])
        env.close()
        return torch.cat(obs)

    a, b = rollout(), rollout()
    assert torch.equal(a, b)
    env = make(env_id, randomization="E6" if "Rail" in env_id else ["tool_pos", "target"])
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    assert not torch.equal(o1, o2)


def test_rail_rests_on_table_without_penetration_or_drift():
    env = make("RlmanReachRail-v1", randomization=["rail_pos", "grasp_site"])
    u = env.unwrapped
    for seed in range(5):
        env.reset(seed=seed)  # the rail starts 1.5 mm above the table and settles at once
        worst_pen = 0.0
        for t in range(200):
            env.step(torch.tensor([[0.0, 0.0, 0.0, 1.0]]))
            if t == 5:
                start = u.rail.pose.p.clone()
                assert start[0, 2].abs().item() < 2e-4  # resting on the table
            lowest = u.rail.pose.p[:, 2] - u.rail.rest_height(u.rail.pose.q, clearance=0.0) + geo.TABLE_TOP_Z
            worst_pen = max(worst_pen, -lowest.item())
        drift = (u.rail.pose.p - start).norm().item()
        assert worst_pen < 5e-4, worst_pen
        assert drift < 2e-4, drift
        assert u.rail.tilt_deg().item() < 0.5


def test_randomised_rail_orientation_starts_the_rail_at_rest_flat_with_a_random_yaw():
    # where a rail dropped with the old code's orientations comes to rest (measured: always
    # flat), without the drop: randomization.rest_orientation
    env = make("RlmanReachRail-v1", randomization="E3")
    u = env.unwrapped
    yaws = []
    for seed in range(8):
        env.reset(seed=seed)
        assert u.rail.tilt_deg().item() < 1e-3
        lowest = u.rail.pose.p[:, 2] - u.rail.rest_height(u.rail.pose.q, clearance=0.0)
        assert 0.0 <= lowest.item() < 2e-3  # just clear of the table
        q = u.rail.pose.q[0]
        yaws.append(2 * torch.atan2(q[3], q[0]).item())
        start = u.rail.pose.p.clone()
        for _ in range(10):
            env.step(torch.tensor([[0.0, 0.0, 0.0, 1.0]]))
        assert u.rail.pose.p[0, 2].abs().item() < 2e-4 and (u.rail.pose.p - start)[0, :2].norm().item() < 2e-4
    assert np.ptp(yaws) > np.radians(20)


@pytest.mark.parametrize("kwargs,needle", [
    (dict(randomization="E9"), "E1"),
    (dict(randomization=["bogus"]), "grasp_site"),
    (dict(volume="middle"), "train"),
    (dict(step_size=-1.0), "step_size"),
    (dict(robot_uids="panda"), "dvrk_psm"),
])
def test_bad_options_raise_value_error_naming_valid_values(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        make("RlmanReachRail-v1", **kwargs)


def test_reach_target_rejects_rail_variables():
    with pytest.raises(ValueError, match="tool_pos"):
        make("RlmanReachTarget-v1", randomization=["rail_pos"])


@pytest.mark.parametrize("env_id", REACH_IDS)
def test_nan_and_wrong_shape_actions_raise(env_id):
    env = make(env_id)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(torch.tensor([[0.0, float("nan"), 0.0, 0.0]]))
    with pytest.raises(ValueError, match="shape"):
        env.step(torch.zeros(1, 7))
    with pytest.raises(ValueError, match="NaN"):
        env.unwrapped.agent.set_action(torch.tensor([[0.0, float("nan"), 0.0, 0.0]]))
    # out-of-range actions are clipped as ManiSkill clips them
    u = env.unwrapped
    before = u.agent.tcp_pos.clone()
    env.step(torch.tensor([[100.0, 0.0, 0.0, 1.0]]))
    assert (u.agent.tcp_pos - before)[0, 0].item() == pytest.approx(u.step_size, rel=0.1)


def test_step_size_and_threshold_options():
    env = make("RlmanReachTarget-v1", step_size=0.002, success_threshold=0.005)
    env.reset(seed=0)
    u = env.unwrapped
    before = u.agent.tcp_pos.clone()
    env.step(torch.tensor([[0.0, 1.0, 0.0, 1.0]]))
    assert (u.agent.tcp_pos - before)[0, 1].item() == pytest.approx(0.002, rel=0.1)
    assert u.success_threshold == 0.005


@pytest.mark.parametrize("volume", ["train", "test"])
def test_sampled_points_lie_in_their_volume(volume):
    from rlman_ms.randomization import in_test_region

    env = make("RlmanReachTarget-v1", randomization=["tool_pos", "target"], volume=volume)
    u = env.unwrapped
    for seed in range(40):
        env.reset(seed=seed)
        for p, lo, hi in ((u.agent.tcp_pos, u.tool_lo, u.tool_hi), (u.goal_pos, u.point_lo, u.point_hi)):
            inside = in_test_region(p).item()
            assert inside == (volume == "test")
            assert torch.all(p[0] >= torch.tensor(lo) - 1e-4) and torch.all(p[0] <= torch.tensor(hi) + 1e-4)
