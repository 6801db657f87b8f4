"""Each baseline script runs for a few hundred steps and writes its outputs; --resume continues
a killed run; evaluate, sweep (local pool and Ray) and plot work on the results."""
import contextlib
import csv
import importlib
import io
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch
import pytest

from rlman_ms.demos.generate import generate

REPO = Path(__file__).resolve().parent.parent
BASELINES = REPO / "baselines"
sys.path.insert(0, str(BASELINES))

# tiny epochs: 1 training episode, 1 test episode (image runs also take small batches: the tests check
# that the scripts run, write their outputs and load back, not how well they learn)
TINY = ["--epoch-episodes", "1", "--eval-episodes", "1", "--final-eval-episodes", "2", "--no-progress"]


def run_script(script, *args, timeout=400, check=True):
    proc = subprocess.run([sys.executable, str(BASELINES / script), *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=REPO)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def run_main(script, *args):
    """In-process: the script's main(argv), which its command line runs, without a new
    interpreter's imports or, for the image scripts, another renderer start-up (the first frame a
    process renders takes 15-30 s on lavapipe, whatever the camera). Returns what it printed.
    The command lines themselves run in the sweep, resume-after-kill and continue tests."""
    module = importlib.import_module(script[:-3])
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        module.main([str(a) for a in args])
    return printed.getvalue()


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def check_outputs(out: Path, total_steps: int, episode_steps: int = 100, num_envs: int = 1):
    rows = read_csv(out / "metrics.csv")
    if rows and rows[0]["epoch"] == "0":  # the pretrained policy's row (ddpg_her.py --bc-pretrain-steps)
        assert rows[0]["env_steps"] == "0"
        rows = rows[1:]
    assert [int(r["epoch"]) for r in rows] == list(range(1, len(rows) + 1))
    assert len(rows) == total_steps // (episode_steps * num_envs)
    for r in rows:
        assert 0 <= float(r["success_at_end"]) <= 1 and 0 <= float(r["success_once"]) <= 1
        assert float(r["final_distance"]) >= 0 and int(r["eval_episodes"]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["env_steps"] == total_steps and summary["epochs"] == len(rows)
    assert set(summary["test"]) >= {"success_at_end", "success_once", "fail_once", "return", "final_distance"}
    assert (out / "final_model.zip").is_file() and len(read_csv(out / "final_eval.csv")) >= 2
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tb").rglob("*"))
    return rows, summary


@pytest.fixture(scope="module")
def pick_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    assert generate("RlmanPickRail-v1", 2, out, seed=0)["kept"] == 2
    return out / "trajectory.h5"


def test_ddpg_her_with_demos(tmp_path, pick_demos):
    out = tmp_path / "ddpg"
    printed = run_main("ddpg_her.py", "--env-id", "RlmanPickRail-v1", "--total-steps", 300, "--learning-starts", 100,
                       "--demos", pick_demos, "--demo-reset-prob", 0.5, "--fail-ends-episode", "--bc-pretrain-steps", 200,
                       "--out", out, *TINY)
    assert "demo buffer: 2 episodes" in printed and "2 end in success" in printed
    # the pretraining fits the demo actions, and the pretrained policy's test is metrics.csv's first row
    bc = re.search(r"BC pretraining: 200 updates, BC loss ([0-9.]+) -> ([0-9.]+)", printed)
    assert bc and float(bc.group(2)) < 0.5 * float(bc.group(1)), printed
    assert read_csv(out / "metrics.csv")[0]["epoch"] == "0"
    assert (out / "demos" / "trajectory.state.pd_ee_delta_pos.physx_cpu.h5").is_file()  # converted with the replay tool
    check_outputs(out, 300)


def test_ppo_subprocess_envs(tmp_path):
    out = tmp_path / "ppo"
    run_main("ppo.py", "--env-id", "RlmanReachRail-v1", "--total-steps", 400, "--num-envs", 2, "--n-steps", 100,
             "--batch-size", 100, "--out", out, *TINY)
    rows, summary = check_outputs(out, 400, num_envs=2)
    assert summary["algo"] == "ppo" and summary["reward_mode"] == "normalized_dense"


def test_sac_her_goal_obs(tmp_path):
    out = tmp_path / "sac"
    run_main("sac.py", "--env-id", "RlmanReachTarget-v1", "--her", "--reward-mode", "sparse", "--total-steps", 300,
             "--learning-starts", 100, "--out", out, *TINY)
    assert json.loads((out / "summary.json").read_text())["algo"] == "sac_her"
    check_outputs(out, 300)


def test_image_dqn(tmp_path):
    import common

    run_main("dqn_image.py", "--env-id", "RlmanReachTarget-v1", "--total-steps", 200, "--learning-starts", 50,
             "--views", "two_views", "--reward-shaping", "progress", "--cnn", "keypoints", "--net-arch", 32, "--batch-size", 16,
             "--expert-episodes", 2, "--demo-pretrain-steps", 10, "--aux-weight", 10, "--aux-parts", "offset", "tool", "goal", "pixels",
             "--aux-pixel-weight", 0.5, "--aux-pretrain-frames", 12, "--aux-pretrain-steps", 150, "--aux-pretrain-loss", 1e6,
             "--aux-pretrain-expert", 0.5, "--out", tmp_path / "dqn", *TINY)
    rows, _ = check_outputs(tmp_path / "dqn", 200)
    assert read_csv(tmp_path / "dqn" / "metrics.csv")[0]["epoch"] == "0"  # the test after demo pretraining
    summary = json.loads((tmp_path / "dqn" / "summary.json").read_text())
    # the loss is under the (huge) stop threshold at the first check, after 100 of the 150 updates
    assert summary["aux_pretrain_frames"] == 12 and summary["aux_pretrain_updates"] == 100
    # the tests report the env's dense reward (<= 0), not the shaped training reward
    assert all(float(r["return"]) <= 0 for r in rows)
    args, model, _ = common.load_run(tmp_path / "dqn")
    assert args.views == "two_views" and model.observation_space.shape == (2, 64, 64)  # two channels, SB3's C x H x W
    assert type(model.q_net.features_extractor).__name__ == "KeypointFeatures"
    assert model.q_net.features_extractor.aux_head.out_features == 9 and model.aux_weight == 10  # 3 regressed parts
    assert (model.aux_pixel_dims, model.aux_pixel_weight) == (8, 0.5)  # 2 views x (target, tool) x (column, row)
    assert model.replay_buffer.aux.shape[-1] == 9 + 8
    run_main("plot.py", "--runs", tmp_path, "--out", tmp_path / "fig")  # final error vs initial distance of its test episodes
    assert (tmp_path / "fig" / "image_reach.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_image_dagger_and_ppo(tmp_path):
    import common

    # DAgger on the frames alone (the expert labels from the state): the encoder and the image kind load back
    run_main("dagger.py", "--env-id", "RlmanReachTarget-v1", "--obs-mode", "image", "--views", "two_views", "--cnn", "keypoints",
             "--total-steps", 100, "--learning-starts", 50, "--batch-size", 16, "--gradient-steps", 1,
             "--out", tmp_path / "dagger_img", *TINY)
    check_outputs(tmp_path / "dagger_img", 100)
    args, model, norm = common.load_run(tmp_path / "dagger_img")
    assert norm is None and model.observation_space.shape == (2, 64, 64)
    assert type(model.actor.features_extractor).__name__ == "KeypointFeatures"
    run_main("ppo_image.py", "--env-id", "RlmanReachTarget-v1", "--total-steps", 100, "--num-envs", 1, "--n-steps", 100,
             "--batch-size", 50, "--out", tmp_path / "ppo_img", *TINY)
    check_outputs(tmp_path / "ppo_img", 100)


def test_aux_replay_buffer_hands_out_the_sampled_rows_aux_values():
    """AuxReplayBuffer keeps info[aux_key] of each transition and gives the sampled rows' values
    with the batch; a missing key is an error that names it."""
    import gymnasium as gym
    import torch

    from dqn_image import AuxReplayBuffer

    obs_space = gym.spaces.Box(0, 255, (2, 8, 8), dtype=np.uint8)
    buffer = AuxReplayBuffer(50, obs_space, gym.spaces.Discrete(7), device="cpu", handle_timeout_termination=False)
    for i in range(30):
        frame = np.full((1, 2, 8, 8), i, dtype=np.uint8)
        buffer.add(frame, frame + 1, np.array([[i % 7]]), np.array([float(i)]), np.array([0.0]),
                   [{"obs_aux_target": np.array([i, -i, 2 * i], dtype=np.float32)}])
    batch = buffer.sample(16)
    index = batch.rewards[:, 0]
    assert torch.equal(batch.observations[:, 0, 0, 0].float(), index)
    assert torch.equal(buffer.last_aux, torch.stack([index, -index, 2 * index], dim=1))
    with pytest.raises(KeyError, match="obs_aux_target"):
        buffer.add(frame, frame, np.array([[0]]), np.array([0.0]), np.array([0.0]), [{}])


def test_tool_to_goal_info_gives_the_offset_before_and_after_each_step():
    """ToolToGoalInfo's obs_tool_to_goal_scaled is the offset (g - p) / omega at the frame the
    action was chosen on: the previous step's (or the reset's) tool_to_goal_scaled; its
    obs_aux_target is, for that same frame, the chosen parts: the offset, then the tool tip's and
    the target's normalised positions."""
    from dqn_image import ToolToGoalInfo
    from rlman_ms.geometry import HOME_POS
    from rlman_ms.learning import make_env

    base = make_env("RlmanReachTarget-v1", "state", control_mode="pd_ee_delta_pos", randomization=["tool_pos", "target"])
    with pytest.raises(ValueError, match="unknown aux parts.*'target'.*valid parts"):
        ToolToGoalInfo(base, ("offset", "target"))
    env = ToolToGoalInfo(base, ("offset", "tool", "goal"))
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(env.action_space.sample())
    _, info = env.reset(seed=3)
    u = env.unwrapped
    omega, home = u.workspace_half_size, np.asarray(HOME_POS)
    read = lambda: (u.goal_pos[0].numpy(), u.agent.tcp_pos[0].numpy())
    goal, tool = read()
    previous = info["tool_to_goal_scaled"]
    np.testing.assert_allclose(previous, (goal - tool) / omega, atol=1e-6)
    for _ in range(5):
        _, _, _, _, info = env.step(np.ones(env.action_space.shape, dtype=np.float32))
        np.testing.assert_array_equal(info["obs_tool_to_goal_scaled"], previous)
        np.testing.assert_allclose(info["obs_aux_target"], np.concatenate([(goal - tool) / omega, (tool - home) / omega,
                                                                           (goal - home) / omega]), atol=1e-5)
        assert not np.allclose(info["tool_to_goal_scaled"], previous)  # the tool moved
        previous = info["tool_to_goal_scaled"]
        goal, tool = read()
    env.close()


def test_keypoint_map_kl_is_zero_on_the_bump_and_pulls_an_unweighted_cell():
    """keypoint_map_kl: zero where keypoints 0 and 1 of each view are the Gaussian bumps at their
    points, positive elsewhere; its gradient raises the target's cell even where the map gives
    that cell almost no weight (which a loss on the expected coordinates barely does); points
    outside the frame are left out."""
    from dqn_image import PIXEL_MAP_SIGMA_CELLS, keypoint_map_kl

    h = w = 8
    centres = (torch.arange(w, dtype=torch.float64) + 0.5) / w * 2 - 1
    coords = torch.tensor([[centres[2], centres[5], centres[6], centres[1], centres[0], centres[0], centres[7], centres[3]]],
                          dtype=torch.float64)  # (1, 2 views x (target, tool) x (column, row))
    sigma = PIXEL_MAP_SIGMA_CELLS * 2 / w

    def bump(column, row):
        g = torch.exp(-0.5 * (((centres[None, :] - column) / sigma) ** 2 + ((centres[:, None] - row) / sigma) ** 2))
        return (g / g.sum()).log()

    points = coords.reshape(2, 2, 2)
    exact = torch.stack([torch.stack([bump(*points[v, k]) for k in range(2)] + [torch.zeros(h, w)]) for v in range(2)])[None]
    assert float(keypoint_map_kl(exact, coords)) == pytest.approx(0.0, abs=1e-9)  # the third keypoint is free

    logits = torch.zeros(1, 2, 3, h, w, dtype=torch.float64)
    logits[0, :, :2, 0, 0] = 12.0  # every supervised map sure of the wrong corner: the right cells weigh ~6e-6
    logits.requires_grad_(True)
    log_weights = torch.log_softmax(logits.flatten(-2), dim=-1).reshape(logits.shape)
    loss = keypoint_map_kl(log_weights, coords)
    loss.backward()
    assert float(loss) > 5.0
    # view 0's target sits at cell (row 5, column 2): its logit's gradient is about minus its bump weight (0.16) over 4 maps
    assert float(logits.grad[0, 0, 0, 5, 2]) < -0.03
    assert float(logits.grad[0, :, 2].abs().max()) == 0.0

    outside = coords.clone()
    outside[0, 0] = 1.5  # view 0's target beyond the right edge
    wrong = exact.clone()
    wrong[0, 0, 0] = torch.full((h, w), -torch.log(torch.tensor(h * w, dtype=torch.float64)))
    assert float(keypoint_map_kl(wrong, coords)) > 0.1
    assert float(keypoint_map_kl(wrong, outside)) == pytest.approx(0.0, abs=1e-9)


def test_tool_to_goal_info_pixels_part_is_where_the_frames_show_target_and_tool():
    """--aux-parts ... pixels: obs_aux_target ends with the frame positions of the target and the
    tool tip in each view (EndoscopeGreyWrapper.frame_coords) of the frame the step was chosen
    on, after the regressed parts whatever the order asked for."""
    from dqn_image import ToolToGoalInfo
    from rlman_ms.learning import DiscreteStepActions, make_env

    base = DiscreteStepActions(make_env("RlmanReachTarget-v1", "image", views="two_views", randomization=["tool_pos", "target"]), 0.5)
    env = ToolToGoalInfo(base, ("pixels", "offset"))
    assert env.parts == ("offset", "pixels")
    grey = env.grey
    u = env.unwrapped
    env.reset(seed=1)
    for _ in range(3):
        expected = grey.frame_coords(torch.stack([u.goal_pos, u.agent.tcp_pos], dim=1))[0].flatten().numpy()
        offset = ((u.goal_pos - u.agent.tcp_pos) / u.workspace_half_size)[0].numpy()
        _, _, _, _, info = env.step(0)
        assert info["obs_aux_target"].shape == (3 + 8,)
        np.testing.assert_allclose(info["obs_aux_target"], np.concatenate([offset, expected]), atol=1e-5)
        assert np.all(np.abs(expected) < 1.0)
    env.close()


def test_aux_pretraining_frames_from_expert_walks_approach_the_target(tmp_path):
    """--aux-pretrain-expert 1: the pretraining frames follow the scripted expert from random tool
    starts, so within an episode the tool-to-target distance never grows (the expert's step, or
    stay, leaves the tip nearest the target) and falls by the walk; the frames are the run's
    observations (two views, channels first) beside their read-out targets. Misused flags are refused."""
    import common
    import dqn_image
    from rlman_ms.learning import DiscreteStepActions

    parse = lambda *flags: common.finish_args(common.build_parser("dqn_image", "", total_steps=100, num_envs=1,
                                                                  reward_mode="dense", obs_modes=("image",)).parse_args(
        ["--env-id", "RlmanReachTarget-v1", "--views", "two_views", "--out", str(tmp_path / "run"), *flags, *TINY]), "dqn_image")
    run = common.Run(parse(), "image", off_policy=True, wrap_env=lambda env: DiscreteStepActions(env, 0.5))
    walk = dqn_image.AUX_EXPERT_STEPS_PER_EPISODE
    frames, targets = dqn_image.collect_aux_frames(run, walk + 10, 0, ["offset", "tool"], expert_prob=1.0, progress=False)
    assert frames.shape == (walk + 10, 2, 64, 64) and frames.dtype == np.uint8 and targets.shape == (walk + 10, 6)
    dist = np.linalg.norm(targets[:, :3], axis=1)  # / omega
    for episode in (dist[:walk], dist[walk:]):
        assert np.all(np.diff(episode) < 0.01)  # never farther by more than 0.5 mm of tracking
    assert dist[walk - 1] < max(dist[0] - 0.3, 0.06)  # 15 mm nearer, or within 3 mm
    assert not np.array_equal(frames[0], frames[walk])  # a new start
    for flags, message in ((["--aux-pretrain-loss", "0.01"], "need --aux-pretrain-steps"),
                           (["--aux-weight", "1", "--cnn", "keypoints", "--aux-pretrain-frames", "10", "--aux-pretrain-steps", "5",
                             "--aux-pretrain-expert", "1.5"], "a probability in [0, 1]")):
        with pytest.raises(SystemExit, match=re.escape(message)):
            dqn_image.main(["--env-id", "RlmanReachTarget-v1", "--out", str(tmp_path / "bad"), *flags, *TINY])


def test_discrete_reach_expert_ends_on_the_target():
    """dqn_image.py's expert on the 7 discrete steps walks the 2.5 mm lattice to the target:
    every episode, from random starts, ends within 3 mm."""
    import dqn_image
    from rlman_ms.learning import DiscreteStepActions, make_env

    env = DiscreteStepActions(make_env("RlmanReachTarget-v1", "state", randomization=["tool_pos", "target"],
                                       control_mode="pd_ee_delta_pos"), 0.5)
    for seed in range(5):
        env.reset(seed=seed)
        for _ in range(100):
            _, _, _, _, info = env.step(dqn_image.discrete_expert_action(env))
        assert info["success"] and info["tool_to_goal_dist"] < 0.003, seed
    env.close()


def checkpoint_progress(out, folders):
    """progress.json of the first of folders (under out) that holds one, or None. The run swaps
    checkpoint folders by renaming them, so a folder can vanish between a check and a read."""
    for folder in folders:
        try:
            return json.loads((out / folder / "progress.json").read_text())
        except FileNotFoundError:
            continue
    return None


@pytest.mark.parametrize("script,total,kill_epoch", [("ddpg_her.py", 800, 3), ("dagger.py", 400, 2)])
def test_resume_after_kill(tmp_path, capsys, script, total, kill_epoch):
    out = tmp_path / "killed"
    cmd = [sys.executable, str(BASELINES / script), "--env-id", "RlmanReachTarget-v1", "--total-steps", str(total),
           "--learning-starts", "100", "--out", str(out), *TINY]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 300
    try:
        while time.time() < deadline:
            progress = checkpoint_progress(out, ["checkpoint"])
            if progress is not None and progress["epoch"] >= kill_epoch:
                break
            time.sleep(0.2)
        else:
            raise AssertionError(f"no checkpoint of epoch {kill_epoch} appeared")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # killed mid-run, as a crash would
        proc.wait()
    assert not (out / "summary.json").exists()
    # a kill between the checkpoint swap's two renames leaves checkpoint.old, which resume takes
    at_kill = checkpoint_progress(out, ["checkpoint", "checkpoint.old"])
    assert at_kill is not None, sorted(p.name for p in out.iterdir())
    # the killed run's folder is moved before it is resumed: it must carry on in its new place
    killed, out = out, tmp_path / "moved"
    killed.rename(out)
    cmd[cmd.index(str(killed))] = str(out)
    tb_before = {p.name for p in (out / "tb").rglob("events.out.tfevents*")}
    # without --resume the folder is refused, with it the run continues from the checkpoint; nor is a
    # resume with other settings than the run's own (the refusals come first: checked in-process)
    module = importlib.import_module(script[:-3])
    with pytest.raises(SystemExit, match="pass --resume to continue it"):
        module.main(cmd[2:])
    with pytest.raises(SystemExit, match=re.escape("learning_starts (100, here 99)")):
        module.main([("99" if a == "100" else a) for a in cmd[2:]] + ["--resume"])
    printed = run_main(script, *cmd[2:], "--resume")
    assert f"resumed {out} at epoch {at_kill['epoch']}, {at_kill['finished_steps']} env steps" in printed
    rows, summary = check_outputs(out, total)
    assert summary["wall_time_s"] >= at_kill["wall_time_s"]
    # the resumed part's TensorBoard log is in the moved folder, and nothing was written to the old one
    assert {p.name for p in (out / "tb").rglob("events.out.tfevents*")} - tb_before
    assert not killed.exists()
    # a finished run is left alone
    module.main(cmd[2:] + ["--resume"])
    assert "finished already" in capsys.readouterr().out


CONTINUE_CASES = [
    # the state DDPG (SB3's HER buffer) and the image DQN, whose replay buffer class is its own
    # (AuxReplayBuffer: a model saved by the command line holds it as __main__'s, and the load rebuilds it)
    ("ddpg_her.py", ["--env-id", "RlmanReachTarget-v1", "--learning-starts", 100, *TINY]),  # HER: >= an episode
    ("dqn_image.py", ["--env-id", "RlmanReachTarget-v1", "--learning-starts", 50, "--views", "two_views",
                      "--cnn", "keypoints", "--net-arch", 32, "--batch-size", 16, "--aux-weight", 10,
                      "--aux-parts", "offset", "pixels", *TINY]),
]


@pytest.mark.parametrize("script,flags", CONTINUE_CASES)
def test_continue_a_finished_run_to_more_steps(tmp_path, script, flags):
    """--continue-from trains a finished run's final model on in a new folder: its epochs first,
    then new ones to --total-steps; a run of other flags, an unfinished one or too few steps are refused."""
    run_script(script, *flags, "--total-steps", 200, "--out", tmp_path / "first")  # the command line's model; continued in-process
    first_rows, first = check_outputs(tmp_path / "first", 200)
    import common

    module = importlib.import_module(script[:-3])
    learning_starts = flags[flags.index("--learning-starts") + 1]
    gamma = json.loads((tmp_path / "first" / "args.json").read_text())["gamma"]  # the script's default

    # a run without extras writes exactly the summary keys take_over leaves out of the extras
    assert set(first) | {"generalisation_gap"} == common.SUMMARY_FIELDS
    printed = run_main(script, *flags, "--total-steps", 400, "--tag", "longer", "--continue-from", tmp_path / "first",
                       "--out", tmp_path / "longer")
    assert f"continuing {tmp_path / 'first'} at epoch 2, 200 env steps" in printed
    rows, summary = check_outputs(tmp_path / "longer", 400)
    assert rows[:2] == first_rows  # the first run's epochs, then the new ones
    assert summary["algo"] == f"{first['algo']}+longer" and summary["continued_at_steps"] == 200
    assert summary["continued_from"] == str((tmp_path / "first").resolve()) and summary["wall_time_s"] > first["wall_time_s"]
    _, first_model, _ = common.load_run(tmp_path / "first")
    _, model, _ = common.load_run(tmp_path / "longer")
    assert model.learning_starts == 200 + learning_starts  # a new replay buffer, refilled for --learning-starts steps after 200
    assert model.replay_buffer is None or model.replay_buffer.size() <= 200  # not the first run's buffer
    assert model._n_updates > first_model._n_updates  # it trained after the refill
    # a continued run continues again: refilled for --learning-starts steps, not for the saved (shifted) value
    run_main(script, *flags, "--total-steps", 600, "--tag", "longer2", "--continue-from", tmp_path / "longer",
             "--out", tmp_path / "longer2")
    _, model2, _ = common.load_run(tmp_path / "longer2")
    assert model2.learning_starts == 400 + learning_starts and model2._n_updates > model._n_updates
    assert check_outputs(tmp_path / "longer2", 600)[0][:4] == rows
    for extra, message in [(["--gamma", 0.5, "--total-steps", 400], f"gamma ({gamma}, here 0.5)"),
                           (["--total-steps", 200], "trained 200 env steps already"),
                           (["--total-steps", 400, "--continue-from", tmp_path / "nothing"], "not a finished run")]:
        cmd = [*flags, "--out", tmp_path / "refused", *extra]
        if "--continue-from" not in cmd:
            cmd += ["--continue-from", tmp_path / "first"]
        with pytest.raises(SystemExit, match=re.escape(message)):  # refused before anything runs: in-process
            module.main([str(a) for a in cmd])
        assert not (tmp_path / "refused").exists()


def test_sweep_evaluate_and_plot(tmp_path):
    root = tmp_path / "runs"
    grid = ["--env-ids", "RlmanReachTarget-v1", "--algos", "ddpg_her", "--total-steps", "200", "--root", str(root)]
    tiny = ["--", "--learning-starts", "100", *TINY]
    # in-process (its runs are subprocesses); the Ray sweep below is the command line
    assert "2 runs to do" in run_main("sweep.py", *grid, "--seeds", "0", "1", "--jobs", "2", *tiny)
    # Ray: a local instance runs the grid's remaining run as a Ray task
    ray = subprocess.run([sys.executable, str(BASELINES / "sweep.py"), *grid, "--seeds", "0", "1", "2", "--ray", "local", *tiny], cwd=REPO, capture_output=True, text=True, timeout=400)
    assert ray.returncode == 0, ray.stdout + ray.stderr
    assert "1 runs to do" in ray.stdout and "2 finished already" in ray.stdout
    runs = sorted(root.glob("RlmanReachTarget-v1/ddpg_her/default-full/seed*"))
    assert [r.name for r in runs] == ["seed0", "seed1", "seed2"]
    for r in runs:
        check_outputs(r, 200)
    again = run_main("sweep.py", *grid, "--seeds", "0", "1", "2", *tiny)
    assert "0 runs to do" in again and "3 finished already" in again

    run_main("evaluate.py", runs[0], "--episodes", 2, "--video", 1, "--volume", "test", "--out", tmp_path / "ev")
    summary = json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert summary["volume"] == "test" and summary["eval_episodes"] == 2 and len(read_csv(tmp_path / "ev" / "episodes.csv")) == 2
    video = Path(summary["videos"][0])
    assert video.is_file() and video.stat().st_size > 10_000

    run_main("plot.py", "--runs", root, "--out", tmp_path / "fig")
    png = tmp_path / "fig" / "curves_RlmanReachTarget-v1.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    table = (tmp_path / "fig" / "results.md").read_text()
    assert len(read_csv(tmp_path / "fig" / "runs.csv")) == 3  # one row per run
    assert "| RlmanReachTarget-v1 | ddpg_her | default | full -> full | 3 |" in table


def test_iqm_and_bootstrap():
    from plot import bootstrap_ci, iqm

    assert iqm([0, 1, 2, 3, 4, 5, 6, 100]) == pytest.approx(3.5)  # the middle half: 2, 3, 4, 5
    lo, hi = bootstrap_ci([0.9, 0.95, 1.0, 0.85])
    assert 0.85 <= lo <= hi <= 1.0


def test_bad_flags_are_refused(tmp_path, capsys):
    """In-process: the scripts' main() is what their command line runs."""
    import ddpg_her
    import ppo
    from rlman_ms.demos import DemoFileError

    with pytest.raises(SystemExit) as exit_info:
        ppo.main(["--env-id", "RlmanNoSuchTask-v1"])
    assert exit_info.value.code != 0 and "invalid choice" in capsys.readouterr().err
    with pytest.raises(DemoFileError, match="demonstration file not found"):
        ddpg_her.main(["--env-id", "RlmanPickRail-v1", "--demos", str(tmp_path / "missing.h5"), "--total-steps", "200",
                       "--out", str(tmp_path / "bad"), *TINY])
    with pytest.raises(SystemExit, match="--no-q-filter needs --demos"):
        ddpg_her.main(["--env-id", "RlmanPickRail-v1", "--no-q-filter", "--out", str(tmp_path / "bad2"), *TINY])


def test_sweep_generates_demos_matched_to_the_preset_and_training_volume(tmp_path):
    root = tmp_path / "runs"
    cmd = [sys.executable, str(BASELINES / "sweep.py"), "--env-ids", "RlmanReachRail-v1", "--algos", "ddpg_her_demos",
           "--presets", "E2", "--volumes", "train", "--eval-volume", "test", "--seeds", "0", "--total-steps", "200",
           "--demo-episodes", "2", "--root", str(root), "--", "--learning-starts", "100", "--demo-reset-prob", "0.5", *TINY]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    demos = root / "_demos" / "RlmanReachRail-v1" / "E2-train" / "trajectory.h5"
    meta = json.loads(demos.with_suffix(".json").read_text())
    assert meta["env_info"]["env_kwargs"]["volume"] == "train" and meta["env_info"]["env_kwargs"]["randomization"] == "E2"
    assert len(meta["episodes"]) == 2
    run = root / "RlmanReachRail-v1" / "ddpg_her_demos" / "E2-train" / "seed0"
    args = json.loads((run / "args.json").read_text())
    assert Path(args["demos"]) == demos and args["demo_reset_prob"] == 0.5
    check_outputs(run, 200)
    summary = json.loads((run / "summary.json").read_text())
    assert summary["eval_volume"] == "test"


def test_a_fail_ends_training_and_test_episodes():
    """fail_ends_episode ends a training episode at a collision (not otherwise); evaluate() ends a
    test episode at its first fail and counts it unsuccessful."""
    import common
    from conftest import into_obstacle_action
    from rlman_ms.learning import make_env

    def drive(u):
        return into_obstacle_action(u)[0].numpy().astype(np.float32)

    def steps_to_end(env):
        env.reset(seed=0)
        for t in range(1, 101):
            _, _, term, trunc, info = env.step(drive(env.unwrapped))
            if term or trunc:
                return t, term, info

    plain = make_env("RlmanPickPlaceRailObstacles-v1", "goal", ignore_terminations=True)
    t, term, info = steps_to_end(plain)
    assert t == 100 and not term  # fixed-length: the collision alone does not end it
    ended = make_env("RlmanPickPlaceRailObstacles-v1", "goal", ignore_terminations=True, fail_ends_episode=True)
    t, term, info = steps_to_end(ended)
    assert t < 60 and term and info["collision"] and info["fail"] and not info["is_success"]

    envs = []

    def make():
        envs.append(make_env("RlmanPickPlaceRailObstacles-v1", "goal", ignore_terminations=True))
        return envs[-1]

    rows = common.evaluate(lambda obs: drive(envs[-1].unwrapped), make, 1, seed_base=0)
    assert rows[0]["steps"] < 60 and rows[0]["fail_once"] and rows[0]["fail_at_end"] and not rows[0]["success_at_end"]


def test_ddpg_values_a_fail_as_an_absorbing_failure():
    import torch
    from ddpg_her import DDPGDemo

    r = torch.tensor([[-1.0], [-1.0], [0.0], [-1.0]])
    done = torch.tensor([[0.0], [1.0], [0.0], [0.0]])
    next_q = torch.tensor([[-10.0], [-3.0], [5.0], [-80.0]])
    target = DDPGDemo.td_target(r, done, next_q, 0.98)
    assert torch.allclose(target, torch.tensor([[-10.8], [-50.0], [0.0], [-50.0]]))  # clipped to [-50, 0]


def test_q_filter_gates_the_bc_loss_unless_turned_off():
    import torch
    from ddpg_her import DDPGDemo

    q_demo, q_pi = torch.tensor([[-5.0], [-9.0], [-2.0]]), torch.tensor([[-6.0], [-4.0], [-2.0]])
    weight, passed = DDPGDemo.bc_weights(q_demo, q_pi)
    assert weight.flatten().tolist() == [1.0, 0.0, 0.0] and torch.equal(weight, passed)  # clone only where demo > policy
    weight, passed = DDPGDemo.bc_weights(q_demo, q_pi, q_filter=False)  # --no-q-filter
    assert weight.flatten().tolist() == [1.0, 1.0, 1.0] and passed.flatten().tolist() == [1.0, 0.0, 0.0]


def test_dagger_executes_the_expert_then_the_policy_and_stores_the_expert_labels(tmp_path, monkeypatch):
    """dagger.py: in the first epoch (beta = 1) the expert drives; with --beta-decay 0 the policy
    drives from the second on; every stored action is the expert's label at that state, which
    differs from what the (barely trained) policy executed there."""
    import dagger

    steps = []  # (executed action, stored action, expert label, policy action) per env step
    sample, expert_action = dagger.DAgger._sample_action, dagger.DAgger.expert_action

    def record_label(self):
        self._label = expert_action(self)
        return self._label

    def record_sample(self, *a, **kw):
        action, stored = sample(self, *a, **kw)
        policy, _ = self.predict(self._last_obs, deterministic=True)
        steps.append((action.copy(), stored.copy(), self._label.copy(), policy))
        return action, stored

    monkeypatch.setattr(dagger.DAgger, "expert_action", record_label)
    monkeypatch.setattr(dagger.DAgger, "_sample_action", record_sample)
    out = tmp_path / "dagger"
    dagger.main(["--env-id", "RlmanReachRail-v1", "--total-steps", "300", "--learning-starts", "100", "--beta-decay", "0",
                 "--out", str(out), *TINY])
    check_outputs(out, 300)
    assert len(steps) == 300
    executed, stored, label, policy = (np.concatenate(x) for x in zip(*steps))
    np.testing.assert_allclose(stored, label, atol=1e-6)  # the action space is [-1, 1]: scaling only rounds
    np.testing.assert_array_equal(executed[:100], label[:100])  # epoch 0: the expert's episode
    np.testing.assert_array_equal(executed[100:], policy[100:])  # beta = 0 afterwards: the policy's
    assert np.abs(executed[100:] - label[100:]).max() > 0.1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["algo"] == "dagger"


def test_dagger_bad_flags_are_refused(tmp_path):
    import dagger

    for flags, message in ((["--demos", str(tmp_path / "x.h5")], "not from --demos"), (["--num-envs", "2"], "--num-envs 1"),
                           (["--beta-decay", "1.5"], "--beta-decay must lie in [0, 1]")):
        with pytest.raises(SystemExit, match=re.escape(message)):
            dagger.main(["--env-id", "RlmanReachRail-v1", "--out", str(tmp_path / "bad"), *flags, *TINY])
    assert not (tmp_path / "bad").exists()
