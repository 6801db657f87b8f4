"""Bad input and faults, as a demanding user meets them: actions of every kind and range, options
out of range, corrupt or mismatched demo files, interrupted conversions and generations, the
same seed in a reused env, and ManiSkill's own wrappers on our tasks."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from rlman_ms import randomization as rnd
from rlman_ms.demos import DemoFileError, convert, load_trajectories, load_transitions
from rlman_ms.demos.generate import generate
from conftest import make

ROOT = Path(__file__).resolve().parents[1]
MODES = {"pd_ee_delta_pos": 4, "pd_ee_delta_pose": 7, "pd_joint_pos": 7, "pd_joint_delta_pos": 7}


def _state(u):
    """Everything the env's next step depends on: the sim state and the task state."""
    return torch.cat([u.get_state(), u.agent.robot.get_drive_targets()], dim=1).clone()


# ------------------------------------------------------------------ actions
@pytest.mark.parametrize("control_mode", list(MODES))
def test_infinite_and_huge_actions_are_clipped_and_never_poison_the_env(control_mode):
    env = make("RlmanPickRail-v1", control_mode=control_mode)
    u = env.unwrapped
    dim = MODES[control_mode]
    env.reset(seed=0)
    for value in (np.inf, -np.inf, 1e38, -1e38, 1e9):
        action = np.full(dim, value, dtype=np.float64)
        obs, reward, *_ = env.step(action)
        assert torch.isfinite(obs).all() and torch.isfinite(reward).all(), (control_mode, value)
        assert torch.isfinite(u.agent.robot.get_qpos()).all() and torch.isfinite(u.agent.robot.get_drive_targets()).all()
    # the env carries on normally afterwards
    env.reset(seed=1)
    obs, reward, *_ = env.step(np.zeros(dim))
    assert torch.isfinite(obs).all()
    env.close()


def test_a_huge_rotation_turns_by_the_full_step_like_a_unit_one():
    from rlman_ms.utils.quat import quat_conj, quat_mul, quat_to_rotvec

    env = make("RlmanReachTarget-v1", control_mode="pd_ee_delta_pose")
    u = env.unwrapped
    turns = []
    for rot in ([1.0, 0.0, 0.0], [1e38, 0.0, 0.0], [np.inf, 3.0, 0.0]):
        env.reset(seed=0)
        before = u.agent.tcp.pose.q.clone()
        env.step(np.array([0.0, 0.0, 0.0, *rot, 1.0], dtype=np.float32))
        turns.append(quat_to_rotvec(quat_mul(u.agent.tcp.pose.q, quat_conj(before)))[0])
    env.close()
    assert turns[0].norm() > 0.09  # ManiSkill's pose controller: 0.1 rad per unit
    for turn in turns[1:]:
        assert torch.allclose(turn, turns[0], atol=1e-4)


def test_joint_position_targets_are_clipped_to_the_joint_limits():
    env = make("RlmanReachTarget-v1", control_mode="pd_joint_pos")
    u = env.unwrapped
    env.reset(seed=0)
    env.step(np.array([1e9, -1e9, np.inf, -np.inf, 5.0, -5.0, 1.0]))
    limits = u.agent.robot.get_qlimits()[0, :6]
    assert torch.equal(u.agent.robot.get_drive_targets()[0, :6], torch.tensor([1.588, -0.925, 0.24, -4.538, 1.396, -1.396]))
    assert (u.agent.robot.get_drive_targets()[0, :6] <= limits[:, 1]).all()
    env.close()


@pytest.mark.parametrize("control_mode", ["pd_joint_pos", "pd_ee_delta_pose", "pd_ee_delta_pos"])
def test_integer_list_tuple_and_tensor_actions_work(control_mode):
    env = make("RlmanReachTarget-v1", control_mode=control_mode)
    dim = MODES[control_mode]
    env.reset(seed=0)
    zero = [0] * dim
    for action in (np.zeros(dim, dtype=np.int64), np.zeros(dim, dtype=np.int8), np.zeros(dim, dtype=np.uint8), zero, tuple(zero),
                   torch.zeros(dim, dtype=torch.int32), torch.zeros(1, dim, dtype=torch.float64), np.zeros((1, dim), np.float16)):
        obs, *_ = env.step(action)
        assert obs.dtype == torch.float32 and torch.isfinite(obs).all()
    for seed in range(3):  # an integer action once broke every later reset
        env.reset(seed=seed)
    env.close()


@pytest.mark.parametrize("action,needle", [
    ("left", "got str"),
    ([0.0, "x", 0.0, 1.0], "got list"),
    (np.zeros(4, dtype=bool), "dtype bool"),
    (np.zeros(4, dtype=complex), "dtype complex"),
    ([[0.0, 1.0], [0.0]], "got list"),
    (object(), "got object"),
    (np.zeros(5), r"shape \(5,\)"),
    (np.zeros((2, 4)), r"shape \(2, 4\)"),
    (np.array([0.0, np.nan, 0.0, 1.0]), "NaN"),
    ({"action": np.zeros(4), "control_mode": "pd_magic"}, "pd_magic"),
    ({"act": np.zeros(4)}, "'action'"),
])
def test_bad_actions_are_refused_with_a_clear_error_and_change_nothing(action, needle):
    env = make("RlmanReachTarget-v1")
    u = env.unwrapped
    env.reset(seed=0)
    env.step(np.array([0.3, -0.2, 0.1, 1.0]))  # moving: a refused step must not even advance time
    before, steps = _state(u), int(u.elapsed_steps[0])
    with pytest.raises(ValueError, match=needle) as err:
        env.step(action)
    if "shape" in needle or "got" in needle or "dtype" in needle:
        assert "(4,)" in str(err.value)  # the expected shape is named
    assert torch.equal(_state(u), before) and int(u.elapsed_steps[0]) == steps
    env.close()


# ------------------------------------------------------------------ options
@pytest.mark.parametrize("kwargs,needle", [
    (dict(step_size=True), "step_size"),
    (dict(step_size=1.0), r"step_size must be a number of metres in \[0.0005, 0.01\]"),
    (dict(step_size=float("nan")), "step_size"),
    (dict(step_size="0.005"), "step_size"),
    (dict(workspace_half_size=10), "workspace_half_size"),
    (dict(workspace_half_size=0.0), "workspace_half_size"),
    (dict(success_threshold=10), "success_threshold"),
    (dict(success_threshold=-0.003), "success_threshold"),
    (dict(randomization=123), "randomization must be"),
    (dict(randomization=b"E1"), "randomization must be"),
    (dict(randomization=["grasp_site", 7]), "variable 7"),
    (dict(randomization="kidney_pose"), "kidney_pose"),  # a variable of another task
    (dict(volume=3), "volume"),
    (dict(control_mode="pd_magic"), "control_mode 'pd_magic'.*pd_ee_delta_pos"),
    (dict(obs_mode="rgbx"), "obs_mode 'rgbx'"),
    (dict(obs_mode="state+smell"), "obs_mode"),
    (dict(reward_mode="shaped"), "reward_mode 'shaped'.*sparse"),
    (dict(grasp_mode="glue"), "grasp_mode"),
])
def test_bad_options_are_value_errors_naming_option_value_and_range(kwargs, needle):
    with pytest.raises(ValueError, match=needle):
        make("RlmanPickRail-v1", **kwargs)


def test_numpy_scalars_and_single_variable_names_are_accepted():
    env = make("RlmanRetrieveRailKidney-v1", step_size=np.float32(0.004), success_threshold=np.float64(0.003),
               workspace_half_size=np.float32(0.04), randomization="kidney_pose")
    u = env.unwrapped
    assert u.randomized == frozenset({"kidney_pose"})
    assert isinstance(u.step_size, float) and u.step_size == pytest.approx(0.004)
    env.close()
    assert make("RlmanPickRail-v1", randomization=("rail_pos",)).unwrapped.randomized == frozenset({"rail_pos"})


def test_unknown_obs_mode_is_refused_under_python_O_too():
    code = "import gymnasium as gym, rlman_ms\ngym.make('RlmanReachTarget-v1', obs_mode='rgbx', render_backend='none')"
    out = subprocess.run([sys.executable, "-O", "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode != 0 and "ValueError: unknown obs_mode 'rgbx'" in out.stderr


# ------------------------------------------------------------------ demo files
@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    assert generate("RlmanPickRail-v1", 3, out, seed=0)["kept"] == 3
    return out / "trajectory.h5"


def _copy(demo, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(demo, folder / "t.h5")
    shutil.copy(demo.with_suffix(".json"), folder / "t.json")
    return folder / "t.h5"


def test_demo_content_is_checked_against_the_env(demo, tmp_path):
    env = make("RlmanPickRail-v1", control_mode="pd_joint_pos")
    # NaN actions
    bad = _copy(demo, tmp_path / "nan")
    with h5py.File(bad, "r+") as f:
        f["traj_1"]["actions"][3, 2] = np.nan
    with pytest.raises(DemoFileError, match=r"t.h5: episode 1: actions holds a non-finite value .* step 3"):
        load_transitions(bad, env)
    # a json that names another control mode than the actions were recorded in
    bad = _copy(demo, tmp_path / "mode")
    meta = json.loads(bad.with_suffix(".json").read_text())
    for e in meta["episodes"]:
        e["control_mode"] = "pd_ee_delta_pos"
    meta["env_info"]["env_kwargs"]["control_mode"] = "pd_ee_delta_pos"
    bad.with_suffix(".json").write_text(json.dumps(meta))
    ee_env = make("RlmanPickRail-v1")
    with pytest.raises(DemoFileError, match="episode 0: actions are 7 wide, the env's action space is 4 wide"):
        load_transitions(bad, ee_env)
    # one episode of the wrong width
    bad = _copy(demo, tmp_path / "width")
    with h5py.File(bad, "r+") as f:
        actions = f["traj_2"]["actions"][()]
        del f["traj_2"]["actions"]
        f["traj_2"]["actions"] = actions[:, :5]
    with pytest.raises(DemoFileError, match="episode 2: actions are 5 wide"):
        load_transitions(bad, env)
    env.close()
    ee_env.close()


def test_an_h5_corrupted_inside_is_a_demo_file_error_naming_the_file(demo, tmp_path):
    bad = _copy(demo, tmp_path / "inside")
    with h5py.File(bad, "r") as f:
        offset = f["traj_1"]["actions"].id.get_offset()
    raw = bytearray(bad.read_bytes())
    raw[offset - 2000: offset + 64] = os.urandom(2064)  # the data and the metadata before it; the header intact
    bad.write_bytes(bytes(raw))
    env = make("RlmanPickRail-v1", control_mode="pd_joint_pos")
    with pytest.raises(DemoFileError, match=str(bad)):
        load_transitions(bad, env)
    env.close()


def test_demo_resets_need_env_states(demo, tmp_path):
    from rlman_ms.learning import DemoStateResets, make_env

    bad = _copy(demo, tmp_path / "states")
    with h5py.File(bad, "r+") as f:
        del f["traj_0"]["env_states"]
    env = make_env("RlmanPickRail-v1", "goal")
    with pytest.raises(DemoFileError, match="episode 0: no env_states"):
        DemoStateResets(env, bad, prob=0.5)
    env.close()


def test_conversion_is_never_reused_half_done(demo, tmp_path):
    src = _copy(demo, tmp_path / "conv")
    target = convert(src, "pd_ee_delta_pos")
    manifest = json.loads(target.with_suffix(".manifest.json").read_text())
    assert manifest["episodes"] == 3 and len(load_trajectories(target, control_mode="pd_ee_delta_pos")) == 3
    stamp = target.stat().st_mtime_ns
    assert convert(src, "pd_ee_delta_pos") == target and target.stat().st_mtime_ns == stamp  # complete: reused
    # a conversion killed midway (a truncated file) is redone, not handed back
    target.write_bytes(target.read_bytes()[:2048])
    assert len(load_trajectories(convert(src, "pd_ee_delta_pos"), control_mode="pd_ee_delta_pos")) == 3
    # a file that loads but holds fewer episodes than the source (a stale 1-of-3 file) is redone
    with h5py.File(target, "r+") as f:
        del f["traj_2"], f["traj_1"]
    meta = json.loads(target.with_suffix(".json").read_text())
    meta["episodes"] = meta["episodes"][:1]
    target.with_suffix(".json").write_text(json.dumps(meta))
    assert len(load_trajectories(convert(src, "pd_ee_delta_pos"), control_mode="pd_ee_delta_pos")) == 3
    # a source that changed since makes the old conversion stale
    with h5py.File(src, "r+") as f:
        f["traj_0"]["actions"][0, 6] = 0.5
    convert(src, "pd_ee_delta_pos")
    assert json.loads(target.with_suffix(".manifest.json").read_text())["source_sha256"] != manifest["source_sha256"]
    assert not list(target.parent.glob(".staging-*"))  # nothing left behind


def test_the_generator_never_replaces_good_demos_unasked(demo, tmp_path):
    folder = tmp_path / "gen"
    src = _copy(demo, folder)
    os.replace(src, folder / "trajectory.h5")
    os.replace(src.with_suffix(".json"), folder / "trajectory.json")
    before = (folder / "trajectory.h5").read_bytes()
    out = subprocess.run([sys.executable, "-m", "rlman_ms.demos.generate", "--env-id", "RlmanPickRail-v1", "--num-episodes", "1",
                          "--out", str(folder)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert out.returncode == 2 and "exists; pass overwrite=True (--overwrite) to replace it" in out.stderr
    assert (folder / "trajectory.h5").read_bytes() == before


def test_an_interrupted_generation_leaves_the_old_demos_intact(demo, tmp_path, monkeypatch):
    import rlman_ms.demos.generate as gen

    folder = tmp_path / "kill"
    src = _copy(demo, folder)
    os.replace(src, folder / "trajectory.h5")
    os.replace(src.with_suffix(".json"), folder / "trajectory.json")
    before = {p.name: p.read_bytes() for p in folder.glob("trajectory.*")}
    real = gen._record

    def killed(*args, **kwargs):
        real(*args, **kwargs)  # writes a whole new trajectory into the staging folder...
        raise KeyboardInterrupt  # ...and is killed before it is moved into place

    monkeypatch.setattr(gen, "_record", killed)
    with pytest.raises(KeyboardInterrupt):
        gen.generate("RlmanPickRail-v1", 1, folder, overwrite=True)
    assert {p.name: p.read_bytes() for p in folder.glob("trajectory.*")} == before
    assert not list(folder.glob(".staging-*"))
    with load_trajectories(folder / "trajectory.h5") as traj:
        assert len(traj) == 3
    monkeypatch.setattr(gen, "_record", real)
    gen.generate("RlmanPickRail-v1", 1, folder, overwrite=True)
    with load_trajectories(folder / "trajectory.h5") as traj:
        assert len(traj) == 1


# ------------------------------------------------------------------ determinism
def _rollout(env, seed, steps=12):
    obs = [env.reset(seed=seed)[0]]
    g = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        obs.append(env.step(torch.rand(1, env.action_space.shape[-1], generator=g) * 2 - 1)[0])
    return torch.cat(obs)


@pytest.mark.parametrize("preset", list(rnd.PRESETS))
def test_same_seed_same_episode_in_one_env_for_every_preset(preset):
    """reset(seed=s) in an env that has run other episodes gives the episode a fresh env gives.
    PhysX keeps contact data across resets, which can move a result by float32 rounding (seen:
    at most 3e-6); a rail dropped tilted once turned that into a millimetre, so the rail now
    starts at rest (rlman_ms.randomization.rest_orientation)."""
    for env_id in ("RlmanPickPlaceRail-v1", "RlmanRetrieveRailKidney-v1", "RlmanPickPlaceRailObstacles-v1"):
        for seed in (5, 8):
            fresh = _rollout(make(env_id, randomization=preset), seed)
            env = make(env_id, randomization=preset)
            _rollout(env, 6)
            _rollout(env, 7)
            again = _rollout(env, seed)
            env.close()
            assert (again - fresh).abs().max().item() < 1e-4, (env_id, preset, seed)


def test_reconfiguring_every_reset_gives_bit_exact_episodes():
    """With ManiSkill's reconfiguration_freq=1 the physics scene is rebuilt at every reset, which
    leaves PhysX nothing to remember: the same seed gives the same episode bit for bit."""
    fresh = _rollout(make("RlmanPickPlaceRailObstacles-v1", randomization="E6"), 5)
    env = make("RlmanPickPlaceRailObstacles-v1", randomization="E6", reconfiguration_freq=1)
    _rollout(env, 6)
    assert torch.equal(_rollout(env, 5), fresh)
    env.close()


# ------------------------------------------------------------------ ManiSkill's own tools
def test_record_episode_with_info_on_video(tmp_path):
    from mani_skill.utils.wrappers.record import RecordEpisode

    env = make("RlmanPickRail-v1", render_mode="rgb_array", render_backend="gpu")
    env = RecordEpisode(env, output_dir=str(tmp_path), save_trajectory=True, save_video=True, info_on_video=True,
                        max_steps_per_video=4, video_fps=20)
    env.reset(seed=0)
    for _ in range(4):
        env.step(env.action_space.sample())
    env.close()
    assert list(tmp_path.glob("*.mp4")) and list(tmp_path.glob("*.h5"))


# ------------------------------------------------------------------ command lines
def _cli_error(main, argv, capsys) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code not in (0, None), argv
    err = capsys.readouterr().err
    return err if isinstance(exit_.value.code, int) else str(exit_.value.code)


@pytest.mark.parametrize("module,argv,needle", [
    ("rlman_ms.bench", ["--env-ids", "NoSuchTask-v1"], "invalid choice: 'NoSuchTask-v1'"),
    ("rlman_ms.bench", ["--configs", "gpu/fast"], "invalid choice: 'gpu/fast'"),
    ("rlman_ms.showcase", ["--env-ids", "NoSuchTask-v1"], "invalid choice"),
    ("rlman_ms.soak", ["--env-ids", "Rlman"], "invalid choice"),
    ("rlman_ms.soak", ["--steps", "0"], "--steps must be at least 1"),
    ("rlman_ms.demos.expert_bench", ["--env-ids", "PickCube-v1"], "invalid choice"),
    ("rlman_ms.demos.generate", ["--env-id", "NoSuchTask-v1"], "invalid choice"),
    ("rlman_ms.demos.generate", ["--env-id", "RlmanPickRail-v1", "--num-episodes", "0"], "--num-episodes must be at least 1"),
    ("rlman_ms.demos.generate", ["--env-id", "RlmanReachRail-v1", "--grasp-mode", "attach", "--out", "{tmp}"], "--grasp-mode applies to the grasping tasks"),
    ("rlman_ms.demos.build_all", ["--env-ids", "NoSuchTask-v1"], "unknown env ids"),
])
def test_command_lines_fail_at_once_with_one_clear_line(module, argv, needle, capsys, tmp_path):
    import importlib

    main = importlib.import_module(module).main
    err = _cli_error(main, [a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    assert needle in err, err
    assert len([line for line in err.splitlines() if "error" in line]) == 1


@pytest.mark.parametrize("make_path", [lambda d: d / "missing.h5", lambda d: d, lambda d: d / "empty.h5"])
def test_the_replay_tool_refuses_a_missing_or_corrupt_file_in_one_line(make_path, tmp_path):
    from rlman_ms.replay import checked_args

    (tmp_path / "empty.h5").write_bytes(b"")
    (tmp_path / "empty.json").write_text("{}")
    with pytest.raises(SystemExit, match=r"^rlman_ms.replay: error: .*(not found|expected a .h5|corrupt|not a ManiSkill)"):
        checked_args(["--traj-path", str(make_path(tmp_path))])


def test_a_jaw_closing_on_a_loose_rail_cannot_fling_it():
    """Found by the soak benchmark: random actions in the obstacle task's physical grasp whip the
    wrist at 80 rad/s near a wrist limit at step 775, a closing jaw is kicked to 100 rad/s in one
    substep and flings the rail 0.4 m. The physical grasp bounds the jaws' speed (80 rad/s); and
    the jaws close as commanded below it."""
    import gymnasium as gym

    from rlman_ms.envs.rail_base import PHYSICAL_JAW_MAX_VELOCITY

    env = gym.make("RlmanPickPlaceRailObstacles-v1", obs_mode="state", render_backend="none", grasp_mode="physical")
    robot = env.unwrapped.agent.robot
    assert all(j.get_max_velocity() == PHYSICAL_JAW_MAX_VELOCITY for n in ("jaw_left", "jaw_right") for j in robot.joints_map[n]._objs)
    env.reset(seed=0)
    for _ in range(10):  # close from fully open
        env.step(torch.tensor([[0.0, 0.0, 0.0, -1.0]]))
    assert float(env.unwrapped.agent.jaw_opening[0]) < 0.05
    env.close()
    from rlman_ms.soak import soak

    row = soak("RlmanPickPlaceRailObstacles-v1", 800, grasp_mode="physical", seed=0, progress=False)
    assert row["rail_escapes"] == 0 and row["non_finite_steps"] == 0
