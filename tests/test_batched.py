"""The batched code paths, run at batch sizes 1, 7 and 64 with different values per env and checked
element by element against the batch-of-one result. The CPU sim holds one env per process, so
these tests call the step and reset paths' tensor functions directly with batched inputs: what
the GPU sim would hand them with num_envs > 1."""
from __future__ import annotations

import functools

import gymnasium as gym
import pytest
import torch

import rlman_ms
from rlman_ms import randomization as rnd
from rlman_ms.experts import make_expert, straight_step
from rlman_ms.robot.controllers import held_orientation_target, joint_targets
from rlman_ms.robot import kinematics as kin
from conftest import make

SIZES = (1, 7, 64)
N = max(SIZES)


def _rows(value, i):
    """Row i of every tensor in value (tensor, tuple/list, dict, Pose-like with .raw_pose)."""
    if isinstance(value, torch.Tensor):
        return value[i:i + 1]
    if hasattr(value, "raw_pose"):
        return value.raw_pose[i:i + 1]
    if isinstance(value, dict):
        return {k: _rows(v, i) for k, v in value.items()}
    return type(value)(_rows(v, i) for v in value)


def _flat(value):
    if isinstance(value, torch.Tensor):
        return [value]
    if hasattr(value, "raw_pose"):
        return [value.raw_pose]
    if isinstance(value, dict):
        return [t for k in sorted(value) for t in _flat(value[k])]
    return [t for v in value for t in _flat(v)]


def check_rowwise(fn, *inputs, sizes=SIZES, atol=1e-6):
    """fn(*inputs[:B]) for each B equals, row by row, fn(*inputs[i:i+1]); and the output's batch
    dimension follows B."""
    for b in sizes:
        batched = fn(*[x[:b] for x in inputs])
        for t in _flat(batched):
            assert t.shape[0] == b, f"batch of {b} gave a leading dimension {t.shape[0]}"
        for i in range(b):
            single = fn(*[x[i:i + 1] for x in inputs])
            for got, want in zip(_flat(_rows(batched, i)), _flat(single)):
                assert torch.allclose(got.double(), want.double(), atol=atol, rtol=0), f"row {i} of a batch of {b} differs"


def uniforms(*shape, seed=0):
    return torch.rand(N, *shape, generator=torch.Generator().manual_seed(seed))


@pytest.fixture(scope="module")
def envs():
    out = {env_id: make(env_id) for env_id in rlman_ms.ENV_IDS}
    for env in out.values():
        env.reset(seed=0)
    yield {k: v.unwrapped for k, v in out.items()}
    for env in out.values():
        env.close()


# ------------------------------------------------------------------ randomisation
@pytest.mark.parametrize("volume", rnd.VOLUMES)
def test_point_samplers_are_per_env(envs, volume):
    u = envs["RlmanPickPlaceRail-v1"]
    saved = u.volume
    try:
        u.volume = volume
        draws = uniforms(4, seed=1)
        check_rowwise(u.sample_point, draws)
        check_rowwise(u.sample_tool_start, draws)
        check_rowwise(u.sample_table_point, draws)
        lo, hi = rnd.point_box(u.workspace_half_size)
        check_rowwise(lambda d: rnd.sample_box(d, lo, hi, volume), draws)
        points = u.sample_point(draws)
        inside = rnd.in_test_region(points)
        if volume == "test":
            assert inside.all()
        elif volume == "train":
            assert not inside.any()
    finally:
        u.volume = saved


def test_rail_orientation_draws_and_rest_poses_are_per_env():
    draws = uniforms(3, seed=2)
    check_rowwise(rnd.sample_rail_orientation, draws)
    q = rnd.sample_rail_orientation(draws)
    check_rowwise(rnd.rest_orientation, q)
    check_rowwise(rnd.euler_xyz_to_quat, draws * 2 - 1)


@pytest.mark.parametrize("env_id", rlman_ms.ENV_IDS)
def test_env_uniforms_follow_env_idx(env_id):
    """Each env's uniforms come from its own seeded RNG: drawing for a subset gives those envs'
    rows of the full draw, whatever the others are (the partial-reset contract)."""
    env = make(env_id)
    env.reset(seed=3)
    u = env.unwrapped
    full = u._draw_uniforms(torch.arange(1))
    env.reset(seed=3)
    again = u._draw_uniforms(torch.tensor([0]))
    for k in full:
        assert full[k].shape[0] == 1 and torch.equal(full[k], again[k])
    env.close()


# ------------------------------------------------------------------ kidney task
def test_kidney_pose_redraw_reachability_and_tool_start_are_per_env(envs):
    u = envs["RlmanRetrieveRailKidney-v1"]
    draws = uniforms(5, seed=4)
    check_rowwise(u._kidney_pose, draws)
    p, q, _ = u._kidney_pose(draws)
    sites = (uniforms(1, seed=5)[:, 0] * len(u._site_local)).long()
    grasp = (uniforms(1, seed=6)[:, 0] * 4).long() + 2
    check_rowwise(u._placement_in_reach, p, q, sites, grasp)
    site_p = p + rlman_ms.utils.quat.quat_rotate(q, u._site_local[sites])
    normal = rlman_ms.utils.quat.quat_rotate(q, u._normal_local[sites])
    check_rowwise(u.placement_rotation, site_p, normal, grasp, atol=1e-5)
    tool_draws = uniforms(16, 4, seed=7)
    check_rowwise(u.tool_start_clear_of_kidney, p, q, tool_draws)


# ------------------------------------------------------------------ obstacles task
def test_obstacle_rest_pose_and_tool_points_are_per_env(envs):
    u = envs["RlmanPickPlaceRailObstacles-v1"]
    p = torch.cat([uniforms(2, seed=8) * 0.1 - 0.05, uniforms(1, seed=9) * 0.02], dim=1)
    q = rnd.sample_rail_orientation(uniforms(3, seed=10))
    check_rowwise(u._predicted_rest_pose, p, q)
    tcp = p + torch.tensor([0.0, 0.0, 0.03])
    wrist = tcp + torch.tensor([0.0, 0.0, 0.0131])
    check_rowwise(lambda t, w: u._tool_points(t, w)[0], tcp, wrist)  # points (B, N, 3); radii are per point


def _layout_inputs(u, seed: int):
    """Per-env different inputs of obstacle_layout: draws, a rail on the table, its grasp site,
    a goal and a tool start."""
    from rlman_ms.envs.pick_place_rail_obstacles import CANDIDATES

    sides, place = uniforms(3, 3, seed=seed), uniforms(3, CANDIDATES, 2, seed=seed + 1)
    xy = u.sample_table_point(uniforms(4, seed=seed + 2))
    rail_p = torch.cat([xy[:, :2], torch.full_like(xy[:, :1], rlman_ms.geometry.TABLE_TOP_Z)], dim=1)
    rail_q = rnd.sample_rail_orientation(uniforms(3, seed=seed + 3))
    site = u.rail.site_offsets[(uniforms(1, seed=seed + 4)[:, 0] * len(u.rail.site_offsets)).long()]
    goal = u.sample_point(uniforms(4, seed=seed + 5))
    tcp = u.sample_tool_start(uniforms(4, seed=seed + 6))
    return sides, place, rail_p, rail_q, site, goal, tcp, tcp + torch.tensor([0.0, 0.0, 0.0131])


@pytest.mark.parametrize("tilted", [False, True], ids=["flat-rail", "rail_orientation"])
def test_obstacle_candidate_placement_is_per_env(envs, tilted):
    from rlman_ms.envs.pick_place_rail_obstacles import PARK_POS

    u = envs["RlmanPickPlaceRailObstacles-v1"]
    saved = u.randomized
    try:
        u.randomized = tuple(saved) + ("rail_orientation",) if tilted else tuple(v for v in saved if v != "rail_orientation")
        inputs = _layout_inputs(u, seed=20)
        check_rowwise(u.obstacle_layout, *inputs)
        sizes, centres = u.obstacle_layout(*inputs)
        parked = (centres - torch.tensor(PARK_POS)).norm(dim=-1) < 1e-6
        # the search found a place for most obstacles (else the test would only see the fallback)
        assert parked.float().mean() < 0.2, f"{parked.float().mean():.0%} of the obstacles parked"
        assert (sizes > 0).all()
    finally:
        u.randomized = saved


def test_obstacle_layout_is_what_the_env_places():
    """The pure layout, fed the env's own inputs at reset, gives the obstacles the env placed."""
    env = make("RlmanPickPlaceRailObstacles-v1")
    u = env.unwrapped
    try:
        for seed in range(3):
            env.reset(seed=seed)
            draws = u._episode_uniforms
            rail = u.rail.pose
            sizes, centres = u.obstacle_layout(
                draws["obstacle_sides"], draws["obstacle_place"], rail.p, rail.q, u.rail.site_offsets[u.grasp_site_idx],
                u.target.pose.p, u.agent.tcp_pos, u.agent.robot.links_map["tool_wrist_link"].pose.p)
            assert torch.equal(sizes, u.obstacle_size) and torch.equal(centres, u.obstacle_centre)
    finally:
        env.close()


def test_obstacle_shield_is_per_env(envs):
    """shield_of over a batch: each row is that env's own safety step. Tools start 4-8 mm above
    an obstacle, half of them holding the rail, with random actions: most rows get changed."""
    u = envs["RlmanPickPlaceRailObstacles-v1"]
    centre = torch.cat([uniforms(3, 2, seed=30) * 0.1 - 0.05, torch.zeros(N, 3, 1)], dim=-1)
    size = 0.01 + uniforms(3, 3, seed=31) * 0.03
    centre[..., 2] = rlman_ms.geometry.TABLE_TOP_Z + size[..., 2] / 2
    tcp = centre[:, 0] + torch.cat([torch.zeros(N, 2), size[:, 0, 2:] / 2 + 0.004 + uniforms(1, seed=32) * 0.004], dim=1)
    wrist = tcp + torch.tensor([0.0, 0.0, 0.0131])
    rail_p = tcp - torch.tensor([0.0, 0.0, rlman_ms.geometry.RAIL_SITE_Z])
    rail_q = rnd.sample_rail_orientation(uniforms(3, seed=33))
    grasped = uniforms(1, seed=34)[:, 0] > 0.5
    action = uniforms(4, seed=35) * 4 - 2

    def shield(a, c, s, t, w, rp, rq, g, climb=False):
        state = dict(tcp=t, wrist=w, rail_pos=rp, rail_quat=rq, obstacle_centre=c, obstacle_size=s, grasped=g)
        return u.shield_of(a, state, 0.002, climb=climb)

    inputs = (action, centre, size, tcp, wrist, rail_p, rail_q, grasped)
    check_rowwise(shield, *inputs)
    changed = (shield(*inputs) - action.clamp(-1, 1)).abs().amax(dim=1) > 1e-4
    assert changed.float().mean() > 0.3
    # the climb, with the tools 4-8 mm beside an obstacle's -x side, below its top, pushed into it
    side = centre[:, 0] - torch.cat([size[:, 0, :1] / 2 + 0.004 + uniforms(1, seed=36) * 0.004, torch.zeros(N, 1),
                                     size[:, 0, 2:] / 4], dim=1)
    pushed = torch.cat([torch.ones(N, 1), uniforms(3, seed=37) * 2 - 1], dim=1)
    beside = (pushed, centre, size, side, side + torch.tensor([0.0, 0.0, 0.0131]),
              side - torch.tensor([0.0, 0.0, rlman_ms.geometry.RAIL_SITE_Z]), rail_q, grasped)
    climbing = lambda *a: shield(*a, climb=True)  # noqa: E731
    check_rowwise(climbing, *beside)
    assert (climbing(*beside)[:, 2] > shield(*beside)[:, 2] + 0.05).float().mean() > 0.3


# ------------------------------------------------------------------ evaluation and rewards
def _info_batch(env, seed: int) -> dict:
    """A batch of N infos with every key the task's evaluate() gives, per-env different values:
    one real info per row, taken at different points of different episodes."""
    u = env.unwrapped
    rows = []
    g = torch.Generator().manual_seed(seed)
    for i in range(N):
        env.reset(seed=i % 5)
        for _ in range(int(torch.randint(0, 12, (1,), generator=g))):
            env.step(env.action_space.sample())
        rows.append(u.evaluate())
    return {k: torch.cat([r[k] for r in rows]) for k in rows[0]}


@pytest.mark.parametrize("env_id", rlman_ms.ENV_IDS)
def test_rewards_from_batched_info_are_per_env(env_id):
    env = gym.make(env_id, obs_mode="state", render_backend="none")
    base = env.unwrapped
    env.action_space.seed(0)
    try:
        info = _info_batch(env, seed=11)
        # mark a few successes so that every reward branch is taken
        info["success"] = info["success"] | (torch.arange(N) % 5 == 0)
        keys = sorted(info)
        inputs = [info[k] for k in keys]

        def rewards(*values):
            batch = dict(zip(keys, values))
            n = len(values[0])
            obs, action = torch.zeros(n, 1), torch.zeros(n, base.action_space.shape[-1])
            return (base.compute_sparse_reward(obs, action, batch), base.compute_dense_reward(obs, action, batch),
                    base.compute_normalized_dense_reward(obs, action, batch))

        check_rowwise(rewards, *inputs)
    finally:
        env.close()


@pytest.mark.parametrize("env_id", rlman_ms.ENV_IDS)
def test_goal_wrapper_compute_reward_is_per_env(env_id):
    from rlman_ms.learning import make_env

    env = make_env(env_id, "goal", reward_mode="sparse")
    obs, _ = env.reset(seed=0)
    achieved = torch.as_tensor(obs["achieved_goal"]).reshape(1, -1).float()
    desired = torch.as_tensor(obs["desired_goal"]).reshape(1, -1).float()
    g = torch.Generator().manual_seed(12)
    a = (achieved + 0.004 * torch.randn(N, achieved.shape[1], generator=g)).numpy()
    d = desired.expand(N, -1).numpy().copy()
    d[::3] = a[::3]  # some achieved exactly
    info = {}
    batched = torch.as_tensor(env.compute_reward(a, d, info))
    for i in range(N):
        single = torch.as_tensor(env.compute_reward(a[i:i + 1], d[i:i + 1], info))
        assert torch.equal(batched[i:i + 1].reshape(-1), single.reshape(-1))
    assert set(batched.unique().tolist()) <= {0.0, -1.0}
    env.close()


# ------------------------------------------------------------------ kinematics and controllers
def test_ik_and_forward_kinematics_are_per_env():
    lo, hi = torch.as_tensor(kin.ARM_LOWER), torch.as_tensor(kin.ARM_UPPER)
    q = (lo + (hi - lo) * (0.2 + 0.6 * uniforms(6, seed=13))).double()
    check_rowwise(kin.tcp_pose_matrix, q)
    pose = kin.tcp_pose_matrix(q)
    check_rowwise(lambda p, r, ref: kin.inverse_kinematics(p, r, q_reference=ref), pose[:, :3, 3], pose[:, :3, :3], q)
    back = kin.inverse_kinematics(pose[:, :3, 3], pose[:, :3, :3], q_reference=q)
    assert torch.allclose(back, q, atol=1e-6)


@pytest.mark.parametrize("control_mode", ["pd_ee_delta_pos", "pd_ee_delta_pose"])
def test_ik_controllers_target_computation_is_per_env(control_mode):
    """The end-effector controllers' path from a normalised action to joint targets (ManiSkill's
    clip and scale, the target pose, the depth limit, the clipped IK and its step bound), batched
    over tool poses across the joint ranges and actions partly out of range."""
    from mani_skill.utils.geometry.rotation_conversions import matrix_to_quaternion
    from mani_skill.utils.structs import Pose

    env = make("RlmanPickPlaceRail-v1", control_mode=control_mode)
    ctrl = env.unwrapped.agent.controller.controllers["arm"]
    lo, hi = torch.as_tensor(kin.ARM_LOWER), torch.as_tensor(kin.ARM_UPPER)
    q = (lo + (hi - lo) * (0.02 + 0.96 * uniforms(6, seed=15))).float()  # near the limits too
    action = (uniforms(ctrl.action_space.shape[-1], seed=16) - 0.5) * 3.0  # a third past the bounds
    if control_mode == "pd_ee_delta_pose":
        # rows 0-7: the wrist pitch at its limit, turned in place past it in each direction
        q[:8, 4] = hi[4]
        action[:8, :3] = 0.0
        action[:8, 3:6] = torch.tensor([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0], [1.0, 1.0, 0], [-1.0, -1.0, 0]])
    pose = kin.tcp_pose_matrix(q.double())
    now_p, now_q = pose[:, :3, 3].float(), matrix_to_quaternion(pose[:, :3, :3]).float()
    hold_q = matrix_to_quaternion(kin.tcp_pose_matrix(q.flip(0).double())[:, :3, :3]).float()

    def targets(q, now_p, now_q, action, hold_q):
        a = ctrl._clip_and_scale_action(action)
        if control_mode == "pd_ee_delta_pos":
            target_p, target_q = held_orientation_target(now_p, a, hold_q)
        else:
            target = ctrl.compute_target_pose(Pose.create_from_pq(now_p, now_q), a)
            target_p, target_q = target.p, target.q
        return joint_targets(target_p, target_q, q, now_p, ctrl.config.min_tcp_depth)

    try:
        check_rowwise(targets, q, now_p, now_q, action, hold_q, atol=1e-5)
        target_p, joints = targets(q, now_p, now_q, action, hold_q)
        # the batch takes every branch: depth-limited, clipped at a limit, held by the step bound
        assert (target_p[:, 2] == -ctrl.config.min_tcp_depth).any()
        assert ((joints == lo.to(joints)) | (joints == hi.to(joints))).any()
        assert (joints == q).all(dim=1).any()
    finally:
        env.close()


def test_expert_steps_are_per_env():
    delta = (uniforms(3, seed=14) - 0.5) * 0.03
    check_rowwise(lambda d: straight_step(d, 0.005), delta)


def _clone(d: dict) -> dict:
    return {k: v.clone() if isinstance(v, torch.Tensor) else v for k, v in d.items()}


def _stack(dicts: list) -> tuple[list, list, dict]:
    """Keys, stacked (N, ...) tensors and the scalar entries of a list of equal-keyed dicts."""
    keys = sorted(k for k, v in dicts[0].items() if isinstance(v, torch.Tensor))
    return keys, [torch.cat([d[k] for d in dicts]) for k in keys], {k: v for k, v in dicts[0].items() if k not in keys}


@functools.lru_cache(maxsize=None)
def _expert_snapshots(env_id: str, grasp_mode: str):
    """N expert states from different episodes and phases (approach, grasp, carry, place, past
    success): what the expert observed and did, and what evaluate() read and gave, at each."""
    env = make(env_id, grasp_mode=grasp_mode) if env_id not in ("RlmanReachTarget-v1", "RlmanReachRail-v1") else make(env_id)
    expert = make_expert(env_id)
    u = env.unwrapped
    states, actions, inputs, infos = [], [], [], []
    seed = 0
    while len(states) < N:
        env.reset(seed=seed)
        for t in range(10_000):
            if t % 4 == 0 and len(states) < N:
                states.append(_clone(expert.observe(env)))
                actions.append(expert.act(env))
                inputs.append(_clone(u.evaluation_inputs()))
                infos.append(_clone(u.evaluate()))
            _, _, _, trunc, _ = env.step(expert(env))
            if bool(trunc[0]):  # on past success: PickRail succeeds at the grasp, then lifts
                break
        seed += 1
    env.close()
    return expert, u, _stack(states), torch.cat(actions), _stack(inputs), {k: torch.cat([i[k] for i in infos]) for k in infos[0]}


@pytest.mark.parametrize("env_id, grasp_mode", [(e, "attach") for e in rlman_ms.ENV_IDS] + [("RlmanRetrieveRailKidney-v1", "physical")])
def test_expert_actions_from_batched_observations_are_per_env(env_id, grasp_mode):
    """Each expert's plan over a batch of N states taken along its own episodes (approach, grasp,
    carry, place) gives, row by row, the action it took in the env at that state. (The kidney
    expert plans differently in the physical grasp; the others plan alike in both.)"""
    expert, _, (keys, batch, scalars), acted, _, _ = _expert_snapshots(env_id, grasp_mode)

    def plan(*values):
        return expert.plan(dict(zip(keys, values), **scalars))

    check_rowwise(plan, *batch, atol=1e-5)
    g = torch.Generator().manual_seed(36)  # rows mixing the terms of different states, as below
    check_rowwise(plan, *[b[torch.randperm(N, generator=g)] for b in batch], atol=1e-5)
    assert torch.allclose(plan(*batch), acted, atol=1e-5, rtol=0)
    if "grasped" in keys and env_id != "RlmanReachRail-v1":  # the batch mixes phases
        grasped = batch[keys.index("grasped")]
        assert grasped.any() and (~grasped).any()


@pytest.mark.parametrize("env_id", rlman_ms.ENV_IDS)
def test_success_and_fail_from_batched_states_are_per_env(env_id):
    """evaluate()'s judgement (success, fail and every info term) over a batch of N states taken
    along the expert's episodes gives, row by row, what evaluate() gave in the env there."""
    _, u, _, _, (keys, batch, scalars), infos = _expert_snapshots(env_id, "attach")

    def judge(*values):
        return u.judge(dict(zip(keys, values), **scalars))

    check_rowwise(judge, *batch)
    # and over rows that mix the terms of different states (each term shuffled on its own), so
    # that every combination of conditions meets in one batch: a judgement that leaks across
    # rows (an any() or a wrong index) shows here
    g = torch.Generator().manual_seed(35)
    check_rowwise(judge, *[b[torch.randperm(N, generator=g)] for b in batch])
    judged = judge(*batch)
    assert sorted(judged) == sorted(infos)
    for k in infos:
        assert torch.equal(judged[k], infos[k]), k
    assert infos["success"].any() and (~infos["success"]).any()  # both outcomes in the batch


def test_grasp_site_choice_positions_and_nearest_site_are_per_env(envs):
    from rlman_ms.envs.rail_base import nearest_site_of
    from rlman_ms.objects.rail import select_sites

    u = envs["RlmanPickPlaceRail-v1"]
    draws = uniforms(1, seed=30)
    check_rowwise(lambda d: u.choose_grasp_site(d, len(d)), draws)
    lo, hi = u.GRASP_SITE_RANGE
    chosen = u.choose_grasp_site(draws, N)
    assert ((chosen >= lo) & (chosen < hi)).all() and len(chosen.unique()) == hi - lo
    assert (u.choose_grasp_site(None, 7) == u.choose_grasp_site(None, 1)).all()
    p = torch.cat([uniforms(2, seed=31) * 0.1 - 0.05, uniforms(1, seed=32) * 0.02], dim=1)
    q = rnd.sample_rail_orientation(uniforms(3, seed=33))
    check_rowwise(u.rail.site_positions_at, p, q)
    sites = u.rail.site_positions_at(p, q)
    check_rowwise(select_sites, sites, chosen)
    tcp = select_sites(sites, chosen) + (uniforms(3, seed=34) - 0.5) * 0.004
    check_rowwise(nearest_site_of, sites, tcp)
