"""The goal-conditioned interface: compute_reward is the env's sparse reward exactly, depends on
the goals only, and the wrappers give SB3 what it expects."""
import numpy as np
import torch
import pytest

import rlman_ms
from rlman_ms import geometry as geo
from rlman_ms.experts import make_expert
from baselines.wrappers import DiscreteStepActions
from rlman_ms.learning import GoalEnvWrapper, make_env, make_vec_env


@pytest.mark.parametrize("env_id", rlman_ms.ENV_IDS)
def test_compute_reward_equals_sparse_reward(env_id):
    env = make_env(env_id, "goal", reward_mode="sparse", ignore_terminations=True)
    expert = make_expert(env_id)
    rng = np.random.default_rng(0)
    rewards, recomputed, goals = [], [], []
    # episode 0: the expert (so that successes occur), 1: the expert with noise, 2: random actions
    for ep, noise in enumerate((0.0, 0.6, None)):
        obs, info = env.reset(seed=ep)
        assert env.observation_space.contains(obs)
        while True:
            a = rng.uniform(-1, 1, env.action_space.shape) if noise is None else \
                np.clip(expert(env).cpu().numpy()[0] + noise * rng.normal(size=env.action_space.shape), -1, 1)
            obs, r, term, trunc, info = env.step(a.astype(np.float32))
            rewards.append(r)
            recomputed.append(float(env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)))
            goals.append((obs["achieved_goal"], obs["desired_goal"]))
            assert (r == 0) == info["success"]
            if trunc:
                break
    rewards, recomputed = np.array(rewards), np.array(recomputed)
    assert np.array_equal(rewards, recomputed)
    assert (rewards == 0).sum() >= 5 and (rewards == -1).sum() >= 5
    # vectorised over a batch, and from the goals alone (no info)
    ach, des = np.stack([g[0] for g in goals]), np.stack([g[1] for g in goals])
    assert np.array_equal(env.compute_reward(ach, des, None), rewards)
    assert np.array_equal(env.compute_reward(ach[None], des[None], None)[0], rewards)
    # relabelled: every achieved goal is its own success, conditions included
    assert np.all(env.compute_reward(ach, ach, None) == 0)
    env.close()


def test_goal_obs_leaves_the_desired_goal_out_of_the_observation():
    env = make_env("RlmanReachTarget-v1", "goal", seed=0)
    obs, _ = env.reset(seed=3)
    goal = obs["desired_goal"]
    u = env.unwrapped
    norm_goal = ((goal - u._home_pos[0].numpy()) / u.workspace_half_size).astype(np.float32)
    # the flat observation does not carry the goal (relabelled goals would contradict it)
    assert not any(np.allclose(obs["observation"][i:i + 3], norm_goal) for i in range(len(obs["observation"]) - 2))
    assert env.compute_reward(obs["achieved_goal"], goal) == -1
    with pytest.raises(ValueError, match="shape"):
        env.compute_reward(obs["achieved_goal"][:2], goal[:2])


def test_conditions_gate_the_reward():
    env = make_env("RlmanPickRail-v1", "goal", seed=0)
    obs, _ = env.reset(seed=0)
    assert env.condition_names == ("grasped",)
    at_site = obs["desired_goal"].copy()
    at_site[3] = 0.0  # the tool at the site, not grasping
    assert env.compute_reward(at_site, obs["desired_goal"]) == -1
    at_site[3] = 1.0
    assert env.compute_reward(at_site, obs["desired_goal"]) == 0


def test_kidney_goal_carries_the_base_normal():
    """The kidney's success needs the base normal within 10 deg of the surface normal: the goals
    carry both normals (so HER relabels the turn), the observation does not restate the goal's."""
    env = make_env("RlmanRetrieveRailKidney-v1", "goal", seed=0)
    obs, _ = env.reset(seed=2)
    u = env.unwrapped
    assert env.goal_dim == 7 and env.condition_names == ("base_on_surface",)
    desired = obs["desired_goal"]
    site_p, site_n = (t[0].numpy() for t in u.target_site)
    assert np.allclose(desired[:3], site_p) and np.allclose(desired[3:6], site_n) and desired[6] == 1
    assert np.allclose(obs["achieved_goal"][3:6], [0, 0, 1], atol=1e-3)  # the rail lies flat at the start
    assert not any(np.allclose(obs["observation"][i:i + 3], site_n) for i in range(len(obs["observation"]) - 2))
    # the base on the site and the surface: success exactly when the normal is within 10 deg
    perp = np.cross(site_n, [1.0, 0.0, 0.0])
    perp /= np.linalg.norm(perp)
    for deg, reward in ((0.0, 0.0), (9.5, 0.0), (10.5, -1.0), (90.0, -1.0)):
        a = np.radians(deg)
        achieved = desired.copy()
        achieved[3:6] = np.cos(a) * site_n + np.sin(a) * perp
        assert env.compute_reward(achieved, desired) == reward, deg
    # a relabelled goal with a turned normal is met by a base turned that way, not by a flat one
    turned = desired.copy()
    turned[3:6] = perp
    flat = desired.copy()
    flat[3:6] = [0.0, 0.0, 1.0]
    assert env.compute_reward(turned, turned) == 0 and env.compute_reward(flat, turned) == -1
    env.close()


def test_state_and_image_kinds_and_errors():
    env = make_env("RlmanReachRail-v1", "state", seed=1)
    obs, _ = env.reset(seed=1)
    assert obs.shape == env.observation_space.shape and obs.dtype == np.float32
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and isinstance(term, bool) and "is_success" in info
    env.close()
    with pytest.raises(ValueError, match="unknown env kind"):
        make_env("RlmanReachRail-v1", "pixels")
    with pytest.raises(ValueError, match="obs_mode"):
        make_env("RlmanReachRail-v1", "state", obs_mode="rgb")
    img = DiscreteStepActions(make_env("RlmanReachTarget-v1", "image", seed=0))
    obs, _ = img.reset(seed=0)
    assert obs.shape == (64, 64, 1) and obs.dtype == np.uint8 and img.observation_space.contains(obs)
    tcp0 = img.unwrapped.agent.tcp_pos.clone()
    img.step(0)  # +x, half a step
    assert 0.002 < (img.unwrapped.agent.tcp_pos - tcp0)[0, 0] < 0.003
    with pytest.raises(ValueError, match="out of range"):
        img.step(7)
    img.close()


def test_subprocess_vec_env():
    venv = make_vec_env("RlmanReachTarget-v1", 2, "goal", seed=5, reward_mode="sparse")
    obs = venv.reset()
    assert obs["observation"].shape[0] == 2
    obs, rewards, dones, infos = venv.step(np.zeros((2, 4), np.float32))
    assert rewards.shape == (2,)
    # HER calls compute_reward through the VecEnv
    r = venv.env_method("compute_reward", obs["achieved_goal"], obs["desired_goal"], infos, indices=[0])[0]
    assert np.array_equal(r, rewards)
    venv.close()


def test_demo_state_resets_start_episodes_in_demo_states():
    from rlman_ms.demos import load_trajectories
    from rlman_ms.learning import DemoStateResets

    path = "demos/RlmanPickRail-v1/scripted/trajectory.h5"
    env = make_env("RlmanPickRail-v1", "goal", reward_mode="sparse", ignore_terminations=True)
    resets = DemoStateResets(env, path, prob=1.0)
    obs, _ = resets.reset(seed=5)
    rail = env.unwrapped.rail.pose.p[0].numpy()
    traj = load_trajectories(path)
    demo_rails = np.concatenate([traj.episode(i)["env_states"]["actors"]["rail"][:, :3] for i in range(len(traj))])
    traj.close()
    # the episode starts at a recorded demo state, not at a freshly sampled one
    assert np.min(np.linalg.norm(demo_rails - rail, axis=1)) < 1e-6
    assert obs["achieved_goal"].shape == env.observation_space["achieved_goal"].shape
    # prob 0: the plain env's episode for the seed
    plain = make_env("RlmanPickRail-v1", "goal", reward_mode="sparse")
    resets.prob = 0.0
    a, _ = resets.reset(seed=11)
    b, _ = plain.reset(seed=11)
    np.testing.assert_allclose(a["observation"], b["observation"], atol=1e-6)
    with pytest.raises(ValueError, match="probability"):
        DemoStateResets(env, path, prob=1.5)
    env.close(); plain.close()


def _flat_state(state) -> np.ndarray:
    if isinstance(state, dict):
        return np.concatenate([_flat_state(state[k]) for k in sorted(state)])
    return np.asarray(state, dtype=np.float64).ravel()


def test_reverse_curriculum_starts_near_the_demo_ends_and_moves_back_on_success(monkeypatch):
    from rlman_ms.demos import index_state
    from rlman_ms.learning import ReverseCurriculumResets

    path = "demos/RlmanPickRail-v1/scripted/trajectory.h5"
    env = make_env("RlmanPickRail-v1", "goal", reward_mode="sparse", ignore_terminations=True)
    cur = ReverseCurriculumResets(env, path, prob=1.0, step=5, window=4, threshold=0.5, hold=3)
    u = env.unwrapped
    demo_states = [[_flat_state(index_state(st, t)) for t in range(n)] for st, n in zip(cur.states, cur.lengths)]

    def start_index():
        """(demo, step) whose recorded state the env is in now."""
        now = _flat_state(u.get_state_dict())
        return min(((i, t) for i in range(len(demo_states)) for t in range(len(demo_states[i]))),
                   key=lambda it: np.abs(demo_states[it[0]][it[1]] - now).max())

    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for seed in range(3):
        cur.reset(seed=seed)
        i, t = start_index()
        assert np.abs(demo_states[i][t] - _flat_state(u.get_state_dict())).max() < 1e-5
        last = cur.lengths[i] - 1
        assert last - 5 <= t <= last - 1, (i, t, last)  # within `back` steps of the demo's end
        outs = [cur.step(zero) for _ in range(8)]
        assert [o[3] for o in outs] == [False] * 7 + [True]  # back + hold steps, then truncated (not terminated)
        assert cur.horizon is None
        # the episode counts as a success when the goal was met at any of its steps
        assert cur.outcomes[-1] == any(bool(o[4]["success"]) for o in outs)
    assert len(cur.outcomes) == 3 and cur.back == 5
    # a window at the threshold moves every start back by a step; a window below it does not
    cur.outcomes = []
    for ok in (True, False, True, False):
        cur.record(ok)
    assert cur.back == 10 and cur.outcomes == []
    for ok in (True, False, False, False):
        cur.record(ok)
    assert cur.back == 10
    saved = cur.curriculum_state()
    cur.record(True)
    cur.load_curriculum_state(saved)
    assert cur.curriculum_state() == saved
    # once back exceeds every demo, the starts are the demos' initial states
    cur.back = int(cur.lengths.max()) + 5
    assert cur.done and all(cur.pick_start()[1] == 0 for _ in range(10))
    # the forward stage: once done, final_prob is the share of demo starts (0: the task's own episodes)
    cur.final_prob = 0.0
    cur.reset(seed=5)
    assert not cur.from_demo and cur.horizon is None
    cur.final_prob = None
    cur.reset(seed=5)
    assert cur.from_demo and cur.horizon is not None
    cur.back = 5
    # judged at the end: an episode that meets the goal and then leaves it is not a success
    cur.judge, cur.outcomes = "end", []
    with monkeypatch.context() as m:  # scripted successes stand in for the env's steps
        for episode in ((False, True, False), (False, False, True)):
            cur.reset(seed=0)
            cur.horizon = 3
            for ok in episode:
                m.setattr(cur.env, "step", lambda a, ok=ok: (None, -1.0, False, False, {"success": ok}))
                cur.step(zero)
    assert cur.outcomes == [False, True]
    cur.judge, cur.outcomes = "once", []
    # prob 0: the task's own episodes, no horizon of the curriculum
    cur.prob = 0.0
    plain = make_env("RlmanPickRail-v1", "goal", reward_mode="sparse")
    a, _ = cur.reset(seed=11)
    b, _ = plain.reset(seed=11)
    np.testing.assert_allclose(a["observation"], b["observation"], atol=1e-6)
    assert cur.horizon is None
    for bad, message in ((dict(step=0), "step must be a whole number"), (dict(threshold=0.0), "threshold must lie in"),
                         (dict(hold=2.5), "hold must be a whole number"), (dict(judge="last"), "unknown curriculum judge"),
                         (dict(final_prob=2.0), "final probability must lie in")):
        with pytest.raises(ValueError, match=message):
            ReverseCurriculumResets(env, path, prob=0.5, **bad)
    env.close(); plain.close()


def test_goal_features_scale_the_goals_and_resolve_millimetres():
    import torch

    from baselines.features import GoalFeatures, goal_policy_kwargs

    env = make_env("RlmanReachRail-v1", "goal", reward_mode="sparse")
    kwargs = goal_policy_kwargs(env)
    assert kwargs["features_extractor_class"] is GoalFeatures
    features = GoalFeatures(env.observation_space, **kwargs["features_extractor_kwargs"])
    obs, _ = env.reset(seed=0)
    batch = {k: torch.as_tensor(v)[None] for k, v in obs.items()}
    out = features(batch)
    n_obs = obs["observation"].shape[0]
    assert out.shape == (1, features.features_dim) and features.features_dim == n_obs + 2 * 4 + 3
    u = env.unwrapped
    home, omega = u._home_pos.cpu().numpy().reshape(-1)[:3], u.workspace_half_size
    np.testing.assert_allclose(out[0, n_obs:n_obs + 3].numpy(), (obs["achieved_goal"][:3] - home) / omega, atol=1e-5)
    # the fine term: a 2 mm offset inside the success ball and a 4 mm one outside differ by
    # ~0.19 in it (0.04 in the coarse coordinates); it saturates far away
    fine = lambda offset: features({**batch, "desired_goal": batch["achieved_goal"] + torch.tensor([[offset, 0, 0, 0]])})[0, -3].item()
    assert abs(fine(0.004) - fine(0.002)) > 0.15
    assert fine(0.2) == pytest.approx(1.0, abs=1e-6) and fine(0.0) == 0.0
    # no fine term when asked
    assert GoalFeatures(env.observation_space, fine_scale=None).features_dim == n_obs + 8
    env.close()


def test_goal_obs_fine_tool_to_site_term():
    fine = make_env("RlmanPickPlaceRail-v1", "goal", fine_scale=0.01)
    plain = make_env("RlmanPickPlaceRail-v1", "goal", fine_scale=None)
    a, _ = fine.reset(seed=4)
    b, _ = plain.reset(seed=4)
    assert a["observation"].shape[0] == b["observation"].shape[0] + 3
    u = fine.unwrapped
    offset = (u.grasp_site_pos - u.agent.tcp_pos)[0].numpy()
    np.testing.assert_allclose(a["observation"][-3:], np.tanh(offset / 0.01), atol=1e-5)
    np.testing.assert_allclose(a["observation"][:-3], b["observation"], atol=1e-6)
    with pytest.raises(ValueError, match="fine_scale"):
        make_env("RlmanPickPlaceRail-v1", "goal", fine_scale=-1.0)
    fine.close(); plain.close()


def test_progress_reward_counts_the_distance_gained_per_step():
    """ProgressReward: a step at the goal earns about +1 step length, a step away about -1,
    staying 0, plus the bonus while successful; the env's own reward is kept in info."""
    from baselines.wrappers import ProgressReward

    env = make_env("RlmanReachTarget-v1", "state", control_mode="pd_ee_delta_pos", reward_mode="dense")
    step = 0.5 * env.unwrapped.step_size
    shaped = ProgressReward(DiscreteStepActions(env, 0.5), step)
    shaped.reset(seed=3)
    u = env.unwrapped
    offset = (u.goal_pos - u.agent.tcp_pos)[0].cpu().numpy()
    axis = int(np.argmax(np.abs(offset)))
    towards = 2 * axis + (0 if offset[axis] > 0 else 1)  # DiscreteStepActions: +x, -x, +y, -y, +z, -z, stay
    away = towards + 1 if towards % 2 == 0 else towards - 1
    rewards = {}
    for name, action in (("towards", towards), ("stay", 6), ("away", away)):
        for _ in range(3):  # the PD tool settles over a few steps; the sum is what a step is worth
            d0 = float(u.evaluate()["tool_to_goal_dist"][0])
            _, r, _, _, info = shaped.step(action)
            rewards.setdefault(name, []).append(r)
            assert r == pytest.approx((d0 - info["tool_to_goal_dist"]) / step, abs=1e-5)
            assert info["task_reward"] == pytest.approx(-info["tool_to_goal_dist"] / u.workspace_half_size, abs=1e-6)
    # along the largest offset axis most of each step is gained or lost (the tool lags its PD
    # target a little and the offset is not all along that axis)
    assert sum(rewards["towards"]) > 1.0 and sum(rewards["away"]) < -1.0
    assert abs(sum(rewards["stay"])) < abs(sum(rewards["towards"])) / 2
    with pytest.raises(ValueError, match="step_length"):
        ProgressReward(env, 0.0)
    bad = ProgressReward(env, step, distance_key="no_such_distance")
    with pytest.raises(KeyError, match="no_such_distance"):
        bad.reset(seed=0)
    env.close()


def test_keypoint_features_give_where_each_view_is_brightest():
    """KeypointFeatures: per view and feature map, the expected image coordinates under a
    spatial softmax. With a sharp 1 x 1 map of the brightness itself, they are where the one
    bright pixel of each view is, in [-1, 1] (x to the right, y down)."""
    import gymnasium as gym
    import torch
    from torch import nn

    from baselines.features import KeypointFeatures

    space = gym.spaces.Box(0, 255, (2, 64, 64), dtype=np.uint8)
    extractor = KeypointFeatures(space, keypoints=4)
    assert extractor.features_dim == 2 * 2 * 4
    frames = torch.rand(3, 2, 64, 64)
    out = extractor(frames)
    assert out.shape == (3, 16) and out.abs().max() <= 1.0
    out.sum().backward()
    assert all(p.grad is not None for p in extractor.parameters())

    extractor.conv = nn.Conv2d(1, 4, 1)
    with torch.no_grad():
        extractor.conv.weight.fill_(200.0)
        extractor.conv.bias.zero_()
    frames = torch.zeros(1, 2, 64, 64)
    frames[0, 0, 16, 48] = 1.0  # view 0: row 16, column 48
    frames[0, 1, 60, 5] = 1.0  # view 1: row 60, column 5
    kx, ky = extractor(frames).reshape(2, 2, 4).unbind(dim=1)  # (views, x|y, keypoints)
    to_unit = lambda i: 2 * i / 63 - 1
    assert torch.allclose(kx[0], torch.full((4,), to_unit(48)), atol=1e-3)
    assert torch.allclose(ky[0], torch.full((4,), to_unit(16)), atol=1e-3)
    assert torch.allclose(kx[1], torch.full((4,), to_unit(5)), atol=1e-3)
    assert torch.allclose(ky[1], torch.full((4,), to_unit(60)), atol=1e-3)

    # map_stride 2: 16 x 16 maps, the same features; nothing but 1 and 2
    coarse = KeypointFeatures(space, keypoints=4, map_stride=2)
    assert coarse(torch.rand(3, 2, 64, 64)).shape == (3, 16) and coarse.last_log_weights.shape == (3, 2, 4, 16, 16)
    with pytest.raises(ValueError, match="map_stride"):
        KeypointFeatures(space, map_stride=4)


def test_keypoint_encoder_timing_covers_both_map_sizes():
    from baselines.features import time_keypoint_updates

    rows = time_keypoint_updates(batch=4, repeats=1)
    assert [(r["map_stride"], r["maps"]) for r in rows] == [(1, (32, 32)), (2, (16, 16))]
    assert all(r["update_ms"] > 0 and r["frame_ms"] > 0 for r in rows)


def test_reward_threshold_tightens_the_reward_not_success():
    """A training reward radius inside the task's: the reward (of steps and of relabelled goals)
    counts a goal only within it, while info["success"], what tests judge, keeps the task's 3 mm."""
    tight = 0.0005  # the expert places within 0.1 mm; it passes through 0.5-3 mm on the way
    env = make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", ignore_terminations=True, reward_threshold=tight)
    assert env.unwrapped.success_threshold == pytest.approx(0.003)
    expert = make_expert("RlmanPickPlaceRail-v1")
    rewards, successes, dists = [], [], []
    for seed in range(2):
        env.reset(seed=seed)
        trunc = False
        while not trunc:
            obs, r, _, trunc, info = env.step(expert(env).cpu().numpy()[0])
            rewards.append(r)
            successes.append(bool(info["success"]))
            dists.append(float(env.goal_distance(obs["achieved_goal"], obs["desired_goal"])))
    rewards, successes, dists = np.array(rewards), np.array(successes), np.array(dists)
    assert (rewards == 0).sum() >= 5
    assert np.all(successes[rewards == 0]) and np.all(dists[rewards == 0] < tight)
    assert np.all(rewards[successes & (dists < tight)] == 0)
    band = successes & (dists >= tight)  # the task's success, short of the training radius
    assert band.any() and np.all(rewards[band] == -1)
    # relabelled goals: 1 mm off is a success of the task's radius, not of the training one
    obs, _ = env.reset(seed=0)
    near = obs["desired_goal"].copy()
    near[0] += 0.001
    loose = make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse")
    loose.reset(seed=0)
    assert env.compute_reward(near, obs["desired_goal"]) == -1 and loose.compute_reward(near, obs["desired_goal"]) == 0
    for bad in (0.0, 0.004):
        with pytest.raises(ValueError, match=r"reward_threshold must lie in \(0, 0.003\]"):
            make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", reward_threshold=bad)
    with pytest.raises(ValueError, match="reward_threshold is a goal env's"):
        make_env("RlmanPickPlaceRail-v1", "state", reward_threshold=tight)
    env.close()
    loose.close()


def test_obstacle_offset_features_measure_the_clearance_that_decides_a_collision():
    """obstacle_scale: the observation gains tanh(offset / scale) of the offsets from the tool tip,
    the wrist and 5 points along the rail to each obstacle's nearest point, after what it held;
    driving the tool into an obstacle takes the tool tip's offset to it to zero as the task
    judges the collision, and the offsets match the obstacle boxes."""
    from conftest import into_obstacle_action

    scale = 0.01
    env = make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse", ignore_terminations=True,
                   obstacle_scale=scale)
    plain = make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse", ignore_terminations=True)
    obs, _ = env.reset(seed=0)
    plain_obs, _ = plain.reset(seed=0)
    n = plain_obs["observation"].shape[0]
    assert obs["observation"].shape == (n + 7 * 3 * 3,) and env.observation_space["observation"].shape == obs["observation"].shape
    assert np.array_equal(obs["observation"][:n], plain_obs["observation"])
    u = env.unwrapped
    k = int(torch.argmax(u.obstacle_size[0, :, 2]))  # the obstacle into_obstacle_action drives into
    lo, hi = u.obstacle_bounds
    tip_gap, hit = [], []
    for _ in range(60):
        obs, _, _, _, info = env.step(into_obstacle_action(u)[0].numpy().astype(np.float32))
        offsets = u.obstacle_offsets()[0]  # (7, 3, 3)
        tip = u.agent.tcp_pos[0]
        # the tip's offset to obstacle k leads to the box's nearest point: on or in the box
        nearest = tip + offsets[0, k]
        assert torch.all(nearest >= lo[0, k] - 1e-6) and torch.all(nearest <= hi[0, k] + 1e-6)
        assert np.allclose(obs["observation"][n:], np.tanh(offsets.reshape(-1).numpy() / scale), atol=1e-6)
        tip_gap.append(torch.linalg.norm(offsets[0, k]).item())
        hit.append(bool(info["collision"]))
    tip_gap, hit = np.array(tip_gap), np.array(hit)
    assert hit.any() and tip_gap[0] > 0.01  # it starts centimetres away and ends in contact
    assert np.all(tip_gap[hit] < 0.003) and tip_gap[~hit].max() > 0.01  # the jaws' capsule: within mm of the tip
    with pytest.raises(ValueError, match="obstacle_scale needs a task with obstacles"):
        make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", obstacle_scale=scale)
    with pytest.raises(ValueError, match="obstacle_scale must be positive metres"):
        make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse", obstacle_scale=0.0)
    with pytest.raises(ValueError, match="obstacle_scale is a goal env's"):
        make_env("RlmanPickPlaceRailObstacles-v1", "state", obstacle_scale=scale)
    env.close()
    plain.close()


def test_obstacle_shield_stops_the_tool_and_a_held_rail_short_of_an_obstacle():
    """shield_margin: driven straight down into the tallest obstacle, the tool stops short of it
    (within a few mm, never in contact) where the plain env collides; a held rail carried over
    the obstacle and pressed down onto it stops above it; the expert's episode, which keeps
    clear of the obstacles, is not changed at all. Bad inputs get the task's errors."""
    from conftest import grasp_with_expert, into_obstacle_action

    margin = 0.002
    shielded = make_env("RlmanPickPlaceRailObstacles-v1", "goal", ignore_terminations=True, shield_margin=margin)
    plain = make_env("RlmanPickPlaceRailObstacles-v1", "goal", ignore_terminations=True)
    u = shielded.unwrapped
    for env in (shielded, plain):
        env.reset(seed=0)
    k = int(torch.argmax(u.obstacle_size[0, :, 2]))  # the obstacle into_obstacle_action drives into
    top = (u.obstacle_centre[0, k, 2] + u.obstacle_size[0, k, 2] / 2).item()
    plain_hit, hit, was_shielded, tip_gap = False, False, False, []
    for _ in range(60):
        _, _, _, _, info = plain.step(into_obstacle_action(plain.unwrapped)[0].numpy().astype(np.float32))
        plain_hit |= bool(info["collision"])
        _, _, _, _, info = shielded.step(into_obstacle_action(u)[0].numpy().astype(np.float32))
        hit |= bool(info["collision"])
        was_shielded |= bool(info["shielded"])
        tip_gap.append(torch.linalg.norm(u.obstacle_offsets()[0, 0, k]).item())
    assert plain_hit and not hit and was_shielded
    # the jaws' capsule (3 mm) plus the margin: it comes down to the obstacle, not stopped far off
    assert min(tip_gap) < 0.003 + margin + 0.0015 and u.agent.tcp_pos[0, 2].item() > top

    # a held rail pressed down onto the obstacle from above
    shielded.reset(seed=1)
    assert grasp_with_expert(shielded)
    k = int(torch.argmax(u.obstacle_size[0, :, 2]))
    top = (u.obstacle_centre[0, k, 2] + u.obstacle_size[0, k, 2] / 2).item()
    for steps, direction in ((6, lambda: torch.tensor([0.0, 0.0, 1.0])),
                             (16, lambda: ((torch.cat([u.obstacle_centre[0, k, :2], torch.tensor([0.06])]) - u.agent.tcp_pos[0]) / u.step_size).clamp(-1, 1)),
                             (16, lambda: torch.tensor([0.0, 0.0, -1.0]))):
        for _ in range(steps):
            action = torch.cat([direction(), torch.tensor([-1.0])]).numpy().astype(np.float32)
            _, _, _, _, info = shielded.step(action)
            assert not info["collision"] and not info["fail"]
    assert info["is_grasped"] and info["shielded"]
    lo, hi = u.obstacle_bounds
    rail_bottom = u.rail.pose.p[0, 2].item()  # the rail's frame sits at its base
    assert top < rail_bottom < top + 0.01  # lowered onto the obstacle, stopped just above it

    # far from the obstacles the shield changes nothing: the expert's episode is the plain one's
    expert = make_expert("RlmanPickPlaceRailObstacles-v1")
    for env in (shielded, plain):
        env.reset(seed=2)
    for _ in range(100):
        _, _, _, _, info = shielded.step(expert(shielded))
        _, _, _, _, plain_info = plain.step(expert(plain))
        assert not info["shielded"]
        # (the two envs' earlier episodes leave PhysX differences of float rounding)
        assert torch.allclose(u.agent.tcp_pos, plain.unwrapped.agent.tcp_pos, atol=1e-5)
    assert info["success"] and plain_info["success"]

    with pytest.raises(ValueError, match="action contains NaN"):
        shielded.step(np.full(4, np.nan, dtype=np.float32))
    with pytest.raises(ValueError, match="action has shape"):
        shielded.step(np.zeros(3, dtype=np.float32))
    with pytest.raises(ValueError, match="needs a task with obstacles"):
        make_env("RlmanPickPlaceRail-v1", "goal", shield_margin=margin)
    with pytest.raises(ValueError, match="needs control_mode='pd_ee_delta_pos'"):
        make_env("RlmanPickPlaceRailObstacles-v1", "goal", shield_margin=margin, control_mode="pd_ee_delta_pose")
    for bad in (0.0, -0.001, float("nan")):
        with pytest.raises(ValueError, match="shield margin must be positive metres"):
            make_env("RlmanPickPlaceRailObstacles-v1", "state", shield_margin=bad)
    shielded.close()
    plain.close()


def test_obstacle_shield_climb_lifts_a_push_against_an_obstacle_over_it():
    """shield_climb: the tool pushed level against the middle of the tallest obstacle's side,
    straight at it, stays stuck beside it with the plain layer (no sideways motion is left) and,
    with the climb, rises over its top and comes down its far side's column, never in contact.
    The expert's episode, which the layer never changes, succeeds with the climb too."""
    outcomes = {}
    for climb in (False, True):
        env = make_env("RlmanPickPlaceRailObstacles-v1", "goal", ignore_terminations=True, shield_margin=0.002,
                       shield_climb=climb)
        u = env.unwrapped
        env.reset(seed=0)
        k = int(torch.argmax(u.obstacle_size[0, :, 2]))
        lo, hi = (b[0, k] for b in u.obstacle_bounds)
        top = hi[2].item()
        front = torch.tensor([lo[0].item() - 0.02, (lo[1] + hi[1]).item() / 2, lo[2].item() + 0.015])
        collided = False

        def step(direction):
            nonlocal collided
            _, _, _, _, info = env.step(torch.cat([direction, torch.tensor([1.0])]).numpy().astype(np.float32))
            collided |= bool(info["collision"])
            return info

        # over the obstacle's top, then down in front of its -x side, 1.5 cm above the table
        for target, steps in (((u.agent.tcp_pos[0, 0], u.agent.tcp_pos[0, 1], top + 0.03), 15),
                              ((front[0], front[1], top + 0.03), 30), (tuple(front), 20)):
            for _ in range(steps):
                step(((torch.tensor(target) - u.agent.tcp_pos[0]) / u.step_size).clamp(-1, 1))
        assert torch.linalg.norm(u.agent.tcp_pos[0] - front) < 0.003
        for _ in range(30):  # full speed along +x, through the obstacle
            info = step(torch.tensor([1.0, 0.0, 0.0]))
        outcomes[climb] = (collided, u.agent.tcp_pos[0, 0].item() - hi[0].item(), u.agent.tcp_pos[0, 2].item() - top,
                           bool(info["shielded"]))
        if climb:
            expert = make_expert("RlmanPickPlaceRailObstacles-v1")
            env.reset(seed=2)
            for _ in range(100):
                _, _, _, _, info = env.step(expert(env))
                assert not info["shielded"]
            assert info["success"]
        env.close()
    collided, past_far_side, above_top, shielded = outcomes[False]
    assert not collided and past_far_side < -0.01 and above_top < -0.005 and shielded  # held beside it, pushing on
    collided, past_far_side, above_top, shielded = outcomes[True]
    assert not collided and past_far_side > 0.05 and above_top > 0.004 and not shielded  # over it and on
    with pytest.raises(ValueError, match="shield_climb is the safety layer's"):
        make_env("RlmanPickPlaceRailObstacles-v1", "goal", shield_climb=True)


def test_other_post_penalty_charges_a_rail_held_by_another_post():
    """other_post_flag: the goals get not_other_post, 1 while the rail is free or held at its
    grasp site and 0 once it is held by another post; the sparse reward of the task's goals is
    unchanged. other_post_penalty: a step holding another post costs 1 + penalty, and so does a
    relabelled goal met there (the achieved goal's own flag), while one met at the site costs 0."""
    from conftest import grasp_with_expert

    env = make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", ignore_terminations=True,
                   other_post_flag=True, other_post_penalty=1.0)
    assert env.condition_names == ("grasped_at_site", "not_other_post") and env.reward_min == -2.0
    obs, _ = env.reset(seed=3)
    assert obs["achieved_goal"][4] == 1.0  # nothing held
    assert grasp_with_expert(env)
    u = env.unwrapped
    hold = np.array([0.0, 0.0, 0.0, -1.0], dtype=np.float32)  # stay, jaws closed
    obs, r, _, _, info = env.step(hold)
    assert info["grasped_at_site"] and obs["achieved_goal"][3:].tolist() == [1.0, 1.0] and r == -1.0
    held_at_site = obs["achieved_goal"].copy()
    # the episode's grasp site moves to the next post: the jaws now hold the rail by another one
    u.grasp_site_idx[:] = (u.grasp_site_idx + 1) % geo.RAIL_NUM_SITES
    obs, r, _, _, info = env.step(hold)
    assert info["is_grasped"] and not info["grasped_at_site"]
    assert obs["achieved_goal"][3:].tolist() == [0.0, 0.0] and r == -2.0
    other_post = obs["achieved_goal"]
    goals = np.stack([held_at_site, other_post])
    assert env.compute_reward(goals, goals).tolist() == [0.0, -1.0]  # relabelled goals met at each step
    # the flag alone changes no reward: the task's sparse reward, -1 off the goal
    flag_only = make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", other_post_flag=True)
    assert flag_only.reward_min == -1.0 and flag_only.compute_reward(goals, goals).tolist() == [0.0, 0.0]
    assert flag_only.observation_space["achieved_goal"].shape == (5,)
    with pytest.raises(ValueError, match="other_post_penalty needs other_post_flag"):
        make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", other_post_penalty=1.0)
    with pytest.raises(ValueError, match="other_post_flag needs a task that carries the rail by its grasp site"):
        make_env("RlmanReachRail-v1", "goal", reward_mode="sparse", other_post_flag=True)
    with pytest.raises(ValueError, match="other_post_flag and other_post_penalty are a goal env's"):
        make_env("RlmanPickPlaceRail-v1", "state", other_post_flag=True)
    for e in (env, flag_only):
        e.close()


def test_collision_penalty_charges_colliding_steps_and_their_relabelled_goals():
    """collision_penalty: a step whose achieved goal has collided costs 1 + penalty, the others
    what the sparse reward gives; a relabelled goal met at a colliding step still costs the
    penalty (it reads the achieved goal's own flag), one met without a collision costs nothing."""
    from conftest import into_obstacle_action

    penalty = 4.0
    env = make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse", ignore_terminations=True,
                   collision_penalty=penalty)
    plain = make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse", ignore_terminations=True)
    assert env.reward_min == -5.0 and plain.reward_min == -1.0
    rewards, collided, plain_rewards, goals = [], [], [], []
    for e, out in ((env, rewards), (plain, plain_rewards)):
        e.reset(seed=0)
        for _ in range(60):
            obs, r, _, _, info = e.step(into_obstacle_action(e.unwrapped)[0].numpy().astype(np.float32))
            out.append(r)
            if e is env:
                collided.append(bool(info["collision"]))
                goals.append(obs["achieved_goal"])
    rewards, collided, plain_rewards = np.array(rewards), np.array(collided), np.array(plain_rewards)
    assert collided.any() and not collided.all()
    assert np.all(rewards[collided] == -1.0 - penalty) and np.all(rewards[~collided] == plain_rewards[~collided])
    assert np.all(plain_rewards[collided] == -1.0)  # the plain sparse reward: a collision costs what a miss does
    # relabelled goals (desired = the achieved goal itself): met, so 0, less the penalty where it collided
    goals = np.array(goals)
    assert np.array_equal(env.compute_reward(goals, goals), np.where(collided, -penalty, 0.0).astype(np.float32))
    with pytest.raises(ValueError, match="collision_penalty needs a task whose goal conditions include no_collision"):
        make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse", collision_penalty=1.0)
    with pytest.raises(ValueError, match="collision_penalty must be a finite number >= 0"):
        make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse", collision_penalty=-1.0)
    with pytest.raises(ValueError, match="change the sparse reward; the env has reward_mode='dense'"):
        make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="dense", collision_penalty=1.0)
    env.close()
    plain.close()
