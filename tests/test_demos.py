"""Demonstrations: generation, ManiSkill's replay tool (both entry points) on our files,
determinism of regeneration, loading for learning and bad input."""
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import h5py
import numpy as np
import pytest

import rlman_ms
from rlman_ms.learning import make_env
from rlman_ms.demos import DemoFileError, load_goal_transitions, load_trajectories, load_transitions
from rlman_ms.demos.generate import generate
from conftest import make

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    res = generate("RlmanPickPlaceRail-v1", 4, out, seed=100)
    assert res["kept"] == 4
    return out / "trajectory.h5"


def test_generated_file_is_maniskill_format_with_seeds(demo):
    meta = json.loads(demo.with_suffix(".json").read_text())
    assert meta["env_info"]["env_id"] == "rlman_ms:RlmanPickPlaceRail-v1"
    assert meta["env_info"]["env_kwargs"]["control_mode"] == "pd_joint_pos"
    eps = meta["episodes"]
    assert len(eps) == 4 and all(e["success"] for e in eps)
    assert [e["episode_seed"] for e in eps] == [e["reset_kwargs"]["seed"] for e in eps]
    with h5py.File(demo) as f:
        g = f["traj_0"]
        assert g["actions"].shape[1] == 7  # six joints + jaw
        assert "env_states" in g and "actors" in g["env_states"] and "task" in g["env_states"]
        assert bool(g["success"][-1])


def test_regenerating_from_seeds_gives_the_same_actions(demo, tmp_path):
    generate("RlmanPickPlaceRail-v1", 4, tmp_path, seed=100)
    with h5py.File(demo) as a, h5py.File(tmp_path / "trajectory.h5") as b:
        for k in a.keys():
            assert np.array_equal(a[k]["actions"][()], b[k]["actions"][()])


def test_hold_to_horizon_demos_run_to_the_step_limit_and_keep_the_goal(kidney_horizon_demo, tmp_path):
    """--hold-to-horizon: the expert steps on past its first success to the task's step limit, and
    the kidney expert keeps the seated rail on its goal to the end (the demos of holding it)."""
    env_id = "RlmanRetrieveRailKidney-v1"
    limit = gym.spec(env_id).max_episode_steps
    meta = json.loads(kidney_horizon_demo.with_suffix(".json").read_text())
    assert meta["source_desc"].endswith("stepped on to the step limit") and meta["episodes"][0]["episode_seed"] == 0
    with h5py.File(kidney_horizon_demo) as f:
        success = f["traj_0"]["success"][()]
        assert f["traj_0"]["actions"].shape[0] == limit
    first = int(np.argmax(success))
    assert 0 < first < limit - 100  # reached well before the limit ...
    assert success[first:].all()  # ... and held from then on
    # without the flag the same seed ends 3 steps after its first success
    short = generate(env_id, 1, tmp_path / "short", seed=0)
    assert short["kept"] == 1
    with h5py.File(tmp_path / "short" / "trajectory.h5") as f:
        assert f["traj_0"]["actions"].shape[0] == first + 4


def test_shipped_horizon_demos_hold_the_goal_to_the_step_limit():
    shipped = ROOT / "demos" / "RlmanRetrieveRailKidney-v1" / "scripted_horizon" / "trajectory.h5"
    if not shipped.exists():
        pytest.skip("no shipped horizon demos in this checkout")
    limit = gym.spec("RlmanRetrieveRailKidney-v1").max_episode_steps
    with h5py.File(shipped) as f:
        assert len(f.keys()) == 50
        for name in f:
            success = f[name]["success"][()]
            assert success.shape[0] == limit and success[-1] and success[np.argmax(success):].all(), name


def test_shipped_demos_regenerate():
    shipped = ROOT / "demos" / "RlmanPickRail-v1" / "scripted" / "trajectory.h5"
    if not shipped.exists():
        pytest.skip("no shipped demos in this checkout")
    meta = json.loads(shipped.with_suffix(".json").read_text())
    first = meta["episodes"][0]["episode_seed"]
    # the first two shipped episodes come from the first two seeds tried
    with h5py.File(shipped) as f:
        want = [f[f"traj_{e['episode_id']}"]["actions"][()] for e in meta["episodes"][:2]]
    out = Path(pytest.importorskip("tempfile").mkdtemp())
    res = generate("RlmanPickRail-v1", 2, out, seed=first)
    with h5py.File(out / "trajectory.h5") as f:
        got = [f[f"traj_{i}"]["actions"][()] for i in range(2)]
    shutil.rmtree(out)
    if res["failed_seeds"]:
        pytest.skip("expert failed within the first seeds; shipped demos skipped them")
    for w, g in zip(want, got):
        assert np.array_equal(w, g)


def _replay(module, demo, *args):
    cmd = [sys.executable, "-m", module, "--traj-path", str(demo), *args]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=demo.parent)
    m = re.search(r"Replayed (\d+) episodes, (\d+)/", out.stdout + out.stderr)
    assert m, out.stderr[-3000:]
    return int(m.group(2)), int(m.group(1))


@pytest.mark.parametrize("module", ["mani_skill.trajectory.replay_trajectory", "rlman_ms.replay"])
def test_replay_tool_converts_to_ee_control(module, demo):
    ok, n = _replay(module, demo, "-o", "state", "-c", "pd_ee_delta_pos", "--save-traj")
    assert ok == n == 4
    converted = demo.parent / "trajectory.state.pd_ee_delta_pos.physx_cpu.h5"
    traj = load_trajectories(converted, control_mode="pd_ee_delta_pos")
    assert traj.episode(0)["actions"].shape[1] == 4
    traj.close()


def test_replay_from_env_states_and_to_other_modes(demo):
    assert _replay("rlman_ms.replay", demo, "--use-env-states", "-o", "state_dict", "--save-traj") == (4, 4)
    assert _replay("rlman_ms.replay", demo, "-o", "state", "-c", "pd_ee_delta_pose", "--count", "2") == (2, 2)
    assert _replay("rlman_ms.replay", demo, "-o", "state", "-c", "pd_joint_delta_pos", "--count", "2") == (2, 2)
    assert _replay("rlman_ms.replay", demo, "--use-env-states", "-o", "rgb", "--count", "1", "--save-traj") == (1, 1)
    with h5py.File(demo.parent / "trajectory.rgb.pd_joint_pos.physx_cpu.h5") as f:
        assert f["traj_0"]["obs"]["sensor_data"]["endoscope"]["rgb"].shape[1:] == (240, 320, 3)


def test_load_transitions_and_goal_form(demo):
    env = make("RlmanPickPlaceRail-v1", control_mode="pd_joint_pos")
    tr = load_transitions(demo, env)
    n = len(tr["action"])
    assert tr["obs"].shape == tr["next_obs"].shape and tr["obs"].shape[0] == n and tr["done"].sum() >= 1
    assert np.allclose(tr["obs"][1:][~tr["done"][:-1]], tr["next_obs"][:-1][~tr["done"][:-1]])
    env.close()
    goal_env = make_env("RlmanPickPlaceRail-v1", "goal", control_mode="pd_joint_pos", reward_mode="sparse", ignore_terminations=True)
    goals = load_goal_transitions(demo, goal_env)
    assert goals["observation"].shape[0] == n
    last = np.where(goals["done"])[0]
    # every demo, re-run in the goal env, ends in success: site on target, grasped at the site
    assert len(last) == 4 and goals["success"][last].all() and np.all(goals["reward"][last] == 0)
    assert np.all(goal_env.compute_reward(goals["next_achieved_goal"], goals["next_desired_goal"]) == goals["reward"])
    with pytest.raises(TypeError, match="GoalEnvWrapper"):
        load_goal_transitions(demo, env)


def test_bad_demo_input_raises_clear_errors(demo, tmp_path):
    env = make("RlmanPickPlaceRail-v1")  # pd_ee_delta_pos
    with pytest.raises(DemoFileError, match="control mode 'pd_joint_pos'"):
        load_transitions(demo, env)
    with pytest.raises(DemoFileError, match="not found"):
        load_trajectories(tmp_path / "nothing.h5")
    bad = tmp_path / "bad"
    bad.mkdir()
    shutil.copy(demo, bad / "t.h5")
    shutil.copy(demo.with_suffix(".json"), bad / "t.json")
    raw = (bad / "t.h5").read_bytes()
    (bad / "t.h5").write_bytes(raw[: len(raw) // 3])  # truncated
    with pytest.raises(DemoFileError, match="corrupt or truncated"):
        load_trajectories(bad / "t.h5")
    shutil.copy(demo, bad / "t.h5")
    meta = json.loads((bad / "t.json").read_text())
    meta["episodes"] = meta["episodes"][:-1]
    (bad / "t.json").write_text(json.dumps(meta))
    with pytest.raises(DemoFileError, match="does not match"):
        load_trajectories(bad / "t.h5")
    meta = json.loads(demo.with_suffix(".json").read_text())
    meta["env_info"]["env_id"] = "rlman_ms:NoSuchTask-v1"
    (bad / "t.json").write_text(json.dumps(meta))
    with pytest.raises(DemoFileError, match="unknown env id"):
        load_trajectories(bad / "t.h5")
    with pytest.raises(DemoFileError, match="RlmanPickRail-v1"):
        load_trajectories(demo, env_id="RlmanPickRail-v1")
    with pytest.raises(ValueError, match="unknown env id"):
        generate("NoSuchTask-v1", 1, tmp_path)
