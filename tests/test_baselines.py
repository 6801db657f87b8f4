"""The baselines: every committed config runs end to end (shortened), its run folder holds what
the report reads, --resume continues a killed run, --continue-from trains a finished one on, the
sweep runs a grid locally and on Ray, configs are validated in one place, and the report is what
the committed results give."""
import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml

from baselines import config as cfgmod
from baselines import registry
from baselines.run import SUMMARY_FIELDS, load_run
from rlman_ms.demos.generate import generate

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "baselines" / "configs"
# tiny epochs: 1 training episode, 1 test episode (the tests check that the runs run, write their
# outputs and load back, not how well they learn)
TINY = ["epoch_episodes=1", "eval_episodes=1", "final_eval_episodes=2"]


def sets(*items):
    return [a for item in (*TINY, *items) for a in ("--set", str(item))]


def train(config, out, *items, extra=()):
    """baselines.train in-process (its command line runs in the kill and sweep tests)."""
    from baselines.train import main

    return main(["--config", str(config), "--out", str(out), "--no-progress", *sets(*items), *map(str, extra)])


def write_config(tmp_path, name="c.yaml", **settings) -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(settings))
    return path


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def check_outputs(out: Path, total_steps: int, episode_steps: int = 100, num_envs: int = 1):
    rows = read_csv(out / "metrics.csv")
    if rows and rows[0]["epoch"] == "0":  # the pretrained policy's row (bc_pretrain_steps, aux pretraining)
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
    assert "/work/" not in (out / "config.yaml").read_text() or str(out).startswith("/work")  # repository-relative paths
    return rows, summary


# ------------------------------------------------------------------ every committed config runs
SHORT = {  # a committed config of each algorithm and observation kind, shortened: (config, total steps, extra settings)
    "ppo": ("RlmanReachRail-v1/ppo.yaml", 400, ["n_steps=100", "batch_size=100"]),
    "sac": ("RlmanReachRail-v1/sac_her.yaml", 300, ["learning_starts=100"]),
    "sac_state": ("RlmanPickPlaceRailObstacles-v1/sac.yaml", 300, ["learning_starts=100"]),
    "ddpg_her": ("RlmanPickRail-v1/ddpg_her_demos.yaml", 300, ["learning_starts=100"]),
    "dagger": ("RlmanPickPlaceRailObstacles-v1/dagger.yaml", 200, ["learning_starts=100"]),
    "dqn_image": ("RlmanReachTarget-v1/dqn_image_20k.yaml", 200,
                  ["learning_starts=50", "batch_size=16", "net_arch=[32]", "aux_pretrain_frames=12", "aux_pretrain_steps=20"]),
}


@pytest.mark.parametrize("name", list(SHORT))
def test_a_committed_config_runs_its_pipeline_end_to_end(name, tmp_path):
    """The config of a published row, with total_steps shortened: the run trains, tests, writes
    what the report reads and loads back."""
    config, steps, extra = SHORT[name]
    out = tmp_path / name
    summary = train(CONFIGS / config, out, f"total_steps={steps}", *extra)
    cfg = cfgmod.load(CONFIGS / config)
    rows, summary = check_outputs(out, steps, num_envs=cfg.num_envs)
    assert summary["label"] == cfg.label and summary["algo"] == cfg.algo and summary["config_file"] == f"baselines/configs/{config}"
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["total_steps"] == steps and saved["seed"] == cfg.seeds[0]
    if cfg.demos:
        assert saved["demos"] == cfg.demos  # relative to the repository, as committed
        assert (out / "demos" / "trajectory.state.pd_ee_delta_pos.physx_cpu.h5").is_file()  # converted with the replay tool
    loaded, model, norm = load_run(out)
    assert model.num_timesteps == steps and loaded.label == cfg.label
    if name == "ddpg_her":  # a run without the switch, tested with it: the jaw commands reach the env as -1 or +1
        from baselines.evaluate import main as evaluate
        from rlman_ms.robot.psm import DVRKPSM as PSM

        sent = []
        original = PSM.set_action
        PSM.set_action = lambda self, action: (sent.append(np.asarray(action, dtype=np.float32).reshape(-1)[-1]), original(self, action))[1]
        try:
            ev = evaluate([str(out), "--episodes", "1", "--video", "0", "--binary-jaw", "--out", str(tmp_path / "ev")])
        finally:
            PSM.set_action = original
        assert ev["binary_jaw"] and ev["eval_episodes"] == 1
        assert len(sent) >= 100 and set(np.unique(sent)) <= {-1.0, 1.0}
    # a run without extras writes exactly the summary keys take_over leaves out of the extras
    extras = set(summary) - SUMMARY_FIELDS
    assert extras <= {"aux_pretrain_frames", "aux_pretrain_updates"}, extras


def test_image_dqn_keeps_its_encoder_views_and_aux_parts(tmp_path):
    out = tmp_path / "dqn"
    config = write_config(tmp_path, algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", reward_mode="dense",
                          views="two_views", reward_shaping="progress", cnn="keypoints", keypoint_stride=2, net_arch=[32], batch_size=16,
                          learning_starts=50, expert_episodes=2, demo_pretrain_steps=10, aux_weight=10,
                          aux_parts=["offset", "tool", "goal", "pixels"], aux_pixel_weight=0.5, aux_pretrain_frames=12,
                          aux_pretrain_steps=150, aux_pretrain_loss=1e6, aux_pretrain_expert=0.5)
    train(config, out, "total_steps=200")
    rows, summary = check_outputs(out, 200)
    assert read_csv(out / "metrics.csv")[0]["epoch"] == "0"  # the test after demo pretraining
    # the loss is under the (huge) stop threshold at the first check, after 100 of the 150 updates
    assert summary["aux_pretrain_frames"] == 12 and summary["aux_pretrain_updates"] == 100
    assert all(float(r["return"]) <= 0 for r in rows)  # the env's dense reward, not the shaped training reward
    cfg, model, _ = load_run(out)
    assert cfg.views == "two_views" and model.observation_space.shape == (2, 64, 64)  # two channels, SB3's C x H x W
    encoder = model.q_net.features_extractor
    assert type(encoder).__name__ == "KeypointFeatures"
    encoder(torch.zeros(1, 2, 64, 64))
    assert encoder.last_log_weights.shape[-2:] == (16, 16)  # keypoint_stride 2: maps at a quarter of the frame
    assert encoder.aux_head.out_features == 9 and model.aux_weight == 10  # 3 regressed parts
    assert (model.aux_pixel_dims, model.aux_pixel_weight) == (8, 0.5)  # 2 views x (target, tool) x (column, row)
    assert model.replay_buffer.aux.shape[-1] == 9 + 8
    # evaluate reads an image run: SB3 keeps the model's image space channel-first, the env gives H x W x C
    from baselines.evaluate import main as evaluate
    ev = evaluate([str(out), "--episodes", "1", "--video", "0", "--out", str(tmp_path / "ev")])
    assert ev["eval_episodes"] == 1 and ev["env_id"] == "RlmanReachTarget-v1"


def test_image_dagger_and_ppo(tmp_path):
    image = dict(env_id="RlmanReachTarget-v1", obs_mode="image", views="two_views", cnn="keypoints")
    train(write_config(tmp_path, "d.yaml", algo="dagger", batch_size=16, gradient_steps=1, learning_starts=50, **image),
          tmp_path / "dagger_img", "total_steps=100")
    check_outputs(tmp_path / "dagger_img", 100)
    _, model, norm = load_run(tmp_path / "dagger_img")
    assert norm is None and model.observation_space.shape == (2, 64, 64)
    assert type(model.actor.features_extractor).__name__ == "KeypointFeatures"
    train(write_config(tmp_path, "p.yaml", algo="ppo", n_steps=100, batch_size=50, reward_mode="dense", **image),
          tmp_path / "ppo_img", "total_steps=100")
    check_outputs(tmp_path / "ppo_img", 100)


@pytest.fixture(scope="module")
def pick_demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("demos")
    assert generate("RlmanPickRail-v1", 2, out, seed=0)["kept"] == 2
    return out / "trajectory.h5"


def test_ddpg_her_with_demos_pretraining_and_fails(tmp_path, pick_demos, capsys):
    """DDPG+HER with everything on: demo buffer, demo-state resets, BC pretraining, fails ending
    episodes, the jaw switch (binary_jaw), which sits under the demo resets and the demo loading,
    and the layer-normalised critic, which its target and a loaded model keep (the actor has none)."""
    from baselines.run import Run
    from baselines.wrappers import BinaryJawActions, find_wrapper

    out = tmp_path / "ddpg"
    config = write_config(tmp_path, algo="ddpg_her", env_id="RlmanPickRail-v1", demos=str(pick_demos), learning_starts=100,
                          demo_reset_prob=0.5, fail_ends_episode=True, bc_pretrain_steps=200, binary_jaw=True,
                          critic_layer_norm=True, net_arch=[64, 64])
    train(config, out, "total_steps=300")
    loaded, model, _ = load_run(out)
    find_wrapper(Run(loaded, out=out).make_one(), BinaryJawActions)  # in every env of the run, training and tests
    norms = {part: [m.normalized_shape for m in getattr(model, part).modules() if isinstance(m, torch.nn.LayerNorm)]
             for part in ("critic", "critic_target", "actor")}
    assert norms == dict(critic=[(64,), (64,)], critic_target=[(64,), (64,)], actor=[]), norms
    printed = capsys.readouterr().out
    assert "demo buffer: 2 episodes" in printed and "2 end in success" in printed
    # the pretraining fits the demo actions, and the pretrained policy's test is metrics.csv's first row
    bc = re.search(r"BC pretraining: 200 updates, BC loss ([0-9.]+) -> ([0-9.]+)", printed)
    assert bc and float(bc.group(2)) < 0.5 * float(bc.group(1)), printed
    assert read_csv(out / "metrics.csv")[0]["epoch"] == "0"
    check_outputs(out, 300)
    # the trained policy from demo states: one episode a step before a demo's end, one from its start
    from baselines.evaluate import main as evaluate
    ev = evaluate([str(out), "--episodes", "0", "--video", "0", "--demo-starts", "1,500", "--demo-episodes", "1",
                   "--out", str(tmp_path / "ev")])
    starts = read_csv(tmp_path / "ev" / "demo_starts.csv")
    assert [(r["back"], r["start_step"] == "0") for r in starts] == [("1", False), ("500", True)], starts
    assert set(ev["demo_starts"]) == {"1", "500"} and ev["demo_starts_file"] == str(pick_demos)


@pytest.mark.parametrize("rate", [1.0, 0.05])
def test_ddpg_her_policy_average_is_what_the_tests_act_with(tmp_path, rate):
    """policy_average: the saved model holds a running average of the actor beside it, predict()
    (the epoch and final tests, evaluate.py) acts with the average, and the exploration with the
    actor. At rate 1 the average is the actor; at 0.05 it lags 80 updates behind and acts otherwise."""
    from baselines.algos.ddpg_her import AveragedActorPolicy

    out = tmp_path / "avg"
    config = write_config(tmp_path, algo="ddpg_her", env_id="RlmanReachRail-v1", learning_starts=100,
                          policy_average=rate, net_arch=[64, 64])
    train(config, out, "total_steps=300")
    check_outputs(out, 300)
    _, model, norm = load_run(out)
    policy = model.policy
    assert isinstance(policy, AveragedActorPolicy) and policy.act_with_average
    gaps = [float((a.detach() - b).abs().max()) for a, b in zip(policy.actor.parameters(), policy.actor_avg.parameters())]

    def observations(n):
        return norm.normalize_obs({k: np.stack([space.sample() for _ in range(n)]) for k, space in norm.observation_space.items()})

    obs = policy.obs_to_tensor(observations(8))[0]
    with torch.no_grad():
        acted, by_actor, by_average = policy._predict(obs), policy.actor(obs), policy.actor_avg(obs)
    assert torch.equal(acted, by_average)
    if rate == 1.0:
        assert max(gaps) < 1e-6 and torch.allclose(by_actor, by_average, atol=1e-6)
    else:
        assert min(gaps) > 0 and not torch.allclose(by_actor, by_average, atol=1e-3)
    # exploration acts with the actor (past learning_starts) and leaves the tests on the average
    model._last_obs, model.random_eps = observations(1), 0.0
    _, explored = model._sample_action(learning_starts=0, action_noise=None, n_envs=1)
    with torch.no_grad():
        expected = policy.actor(policy.obs_to_tensor(model._last_obs)[0]).numpy()
    assert np.allclose(explored, expected, atol=1e-5) and policy.act_with_average
    # evaluate.py tests the average, or with --online-actor the actor: other actions, another episode
    from baselines.evaluate import main as evaluate
    from baselines.run import RunError

    tested = {flag: evaluate([str(out), "--episodes", "1", "--video", "0", "--out", str(tmp_path / f"ev{flag}"), *flag.split()])
              for flag in ("", "--online-actor")}
    assert (tested[""]["actor"], tested["--online-actor"]["actor"]) == ("average", "online")
    if rate != 1.0:
        assert tested[""]["final_distance"] != tested["--online-actor"]["final_distance"]
        plain = tmp_path / "plain"
        train(write_config(tmp_path, "plain.yaml", algo="ddpg_her", env_id="RlmanReachRail-v1", learning_starts=100,
                           net_arch=[64, 64]), plain, "total_steps=100")
        with pytest.raises(RunError, match="--online-actor: this run's tests act with its actor already"):
            evaluate([str(plain), "--episodes", "1", "--video", "0", "--online-actor"])


def test_kidney_curriculum_on_demos_held_to_the_horizon(kidney_horizon_demo, tmp_path, capsys):
    """The kidney's _horizon row, shortened and on one demo of its kind (generated here, not the
    shipped 50, to keep the conversion short): the demo buffer holds the whole 200-step demo, its
    end in success, and the curriculum's first starts have the rail seated on its goal."""
    from rlman_ms.learning import ReverseCurriculumResets, make_env

    config = CONFIGS / "RlmanRetrieveRailKidney-v1" / "ddpg_her_demos_curriculum_forward_stable_horizon.yaml"
    cfg = cfgmod.load(config)
    assert cfg.demos == "demos/RlmanRetrieveRailKidney-v1/scripted_horizon/trajectory.h5" and cfg.demo_curriculum
    # its _layernorm row changes the critic only (the LayerNorm itself: the DDPG+HER test above)
    layernorm = vars(cfgmod.load(config.with_name(config.stem + "_layernorm.yaml")))
    changed = {k for k in set(layernorm) | set(vars(cfg)) if layernorm.get(k) != vars(cfg).get(k)}
    assert changed <= {"label", "description", "config_file", "critic_layer_norm"} and layernorm["critic_layer_norm"], changed
    demos = kidney_horizon_demo
    out = tmp_path / "run"
    train(config, out, "total_steps=300", "learning_starts=201", f"demos={demos}")  # after a first 200-step episode
    # the whole demo, converted to the run's pd_ee_delta_pose (the replay tool splits its larger steps)
    buffered = re.search(r"demo buffer: 1 episodes, (\d+) transitions, 1 end in success", capsys.readouterr().out)
    assert buffered and int(buffered.group(1)) >= 200
    check_outputs(out, 300, episode_steps=200)
    env = make_env("RlmanRetrieveRailKidney-v1", "goal")
    cur = ReverseCurriculumResets(env, demos, prob=1.0, step=cfg.curriculum_step)
    for seed in range(3):
        _, info = cur.reset(seed=seed)
        assert cur.from_demo and info["success"]  # a start in the held part: the rail already on its goal
    env.close()


# ------------------------------------------------------------------ configs
@pytest.mark.parametrize("settings,message", [
    (dict(algo="ppo", env_id="RlmanReachRail-v1", lr_typo=1), r"unknown keys \['lr_typo'\] for algo 'ppo'; valid keys"),
    (dict(algo="nope", env_id="RlmanReachRail-v1"), "algo must be one of"),
    (dict(algo="ppo"), "env_id is required"),
    (dict(algo="ppo", env_id="RlmanReachRail-v1", lr=-1.0), r"lr: -1.0 must be > 0"),
    (dict(algo="ppo", env_id="RlmanReachRail-v1", lr="fast"), r"lr: 'fast' is not int or float"),
    (dict(algo="ppo", env_id="RlmanReachRail-v1", total_steps=True), "total_steps: True is not int"),
    (dict(algo="ppo", env_id="RlmanReachRail-v1", volume="middle"), r"volume: 'middle' is not one of"),
    (dict(algo="ppo", env_id="RlmanReachRail-v1", randomization="E9"), "randomization: 'E9' must be a preset"),
    (dict(algo="ppo", env_id="RlmanReachRail-v1", batch_size=5000), "batch_size 5000 exceeds a rollout"),
    (dict(algo="sac", env_id="RlmanReachRail-v1", her=True, reward_mode="dense"), "her: HER relabels the sparse reward"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", q_filter=False), "q_filter: needs demos"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", reward_threshold=-0.002), r"reward_threshold: -0.002 must be > 0"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", demo_reset_prob=0.5), "demo_reset_prob: needs demos"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", demos="demos/nothing.h5"), "demos: no such file"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", demos="demos/RlmanPickRail-v1/scripted/trajectory.h5",
          demo_curriculum=True), "demo_curriculum: needs demo_reset_prob > 0"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", curriculum_threshold=0.0), r"curriculum_threshold: 0.0 must lie in \(0, 1\]"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", curriculum_judge="end"), "curriculum_judge: needs demo_curriculum"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", her_keep_share=0.5), "her_keep_share: needs her_keep_conditions"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", her_keep_conditions=True, her_keep_share=1.5), r"her_keep_share: 1.5 must lie in \[0, 1\]"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", curriculum_judge="last"), r"curriculum_judge: 'last' is not one of \['once', 'end'\]"),
    (dict(algo="ddpg_her", env_id="RlmanPickRail-v1", curriculum_final_prob=1.5), r"curriculum_final_prob: 1.5 must lie in \[0, 1\]"),
    (dict(algo="dagger", env_id="RlmanPickRail-v1", beta_decay=1.5), r"beta_decay: 1.5 must lie in \[0, 1\]"),
    (dict(algo="dagger", env_id="RlmanPickRail-v1", num_envs=2), "num_envs: dagger labels one in-process env"),
    (dict(algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", aux_pretrain_loss=0.01),
     "they need aux_pretrain_steps"),
    (dict(algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", aux_weight=1.0), "needs cnn keypoints"),
    (dict(algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", aux_parts=["depth"]), "aux_parts"),
    (dict(algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", demo_pretrain_steps=5), "needs expert_episodes"),
])
def test_bad_configs_are_refused_naming_the_key(settings, message, tmp_path):
    path = write_config(tmp_path, **settings)
    with pytest.raises(cfgmod.ConfigError, match=message) as err:
        cfgmod.load(path)
    assert str(path) in str(err.value)
    # and on the command line: one line, before any run folder exists
    with pytest.raises(SystemExit, match="error: "):
        train(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_set_overrides_extends_and_every_committed_config_resolves(tmp_path):
    base = write_config(tmp_path, "base.yaml", algo="ddpg_her", env_id="RlmanReachRail-v1", lr=0.002, seeds=[3, 4])
    child = write_config(tmp_path, "child.yaml", extends="base.yaml", label="child", total_steps=9000)
    cfg = cfgmod.load(child, cfgmod.parse_set(["gamma=0.9", "net_arch=[64, 64]"]))
    assert (cfg.lr, cfg.label, cfg.total_steps, cfg.gamma, cfg.net_arch, cfg.seed) == (0.002, "child", 9000, 0.9, [64, 64], 3)
    with pytest.raises(cfgmod.ConfigError, match="key=value"):
        cfgmod.parse_set(["gamma"])
    labels = set()
    for path in cfgmod.all_configs():
        c = cfgmod.load(path)
        key = (c.env_id, c.label, str(c.randomization), c.volume)
        assert key not in labels, f"two configs write the same run folders: {path}"
        labels.add(key)


def test_the_library_never_imports_the_baselines_or_their_dependencies():
    code = ("import sys, rlman_ms, rlman_ms.learning, rlman_ms.demos, rlman_ms.experts, rlman_ms.bench\n"
            "bad = [m for m in sys.modules if m.split('.')[0] in ('stable_baselines3', 'tensorboard', 'ray', 'baselines')]\n"
            "assert not bad, bad")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    text = "\n".join(p.read_text() for p in (REPO / "rlman_ms").rglob("*.py")) + \
        "\n".join(p.read_text() for p in (REPO / "baselines").rglob("*.py"))
    assert "sys.path" not in text


def test_the_baselines_import_graph_has_no_cycle():
    import ast

    modules = {}
    for path in (REPO / "baselines").rglob("*.py"):
        name = ".".join(path.relative_to(REPO).with_suffix("").parts).removesuffix(".__init__")
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("baselines"):
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("baselines")}
        modules[name] = deps
    state = {}

    def visit(m, stack):
        if state.get(m) == "done":
            return
        assert state.get(m) != "open", f"import cycle: {' -> '.join(stack + [m])}"
        state[m] = "open"
        for d in modules.get(m, ()):
            visit(d, stack + [m])
        state[m] = "done"

    for m in modules:
        visit(m, [])
    # the framework never imports an algorithm (the registry names them; they import it)
    for m, deps in modules.items():
        if not m.startswith("baselines.algos"):
            assert not any(d.startswith("baselines.algos") for d in deps), (m, deps)


# ------------------------------------------------------------------ resume, continue
def checkpoint_progress(out, folders):
    """progress.json of the first of folders (under out) that holds one, or None. The run swaps
    checkpoint folders by renaming them, so a folder can vanish between a check and a read."""
    for folder in folders:
        try:
            return json.loads((out / folder / "progress.json").read_text())
        except FileNotFoundError:
            continue
    return None


CURRICULUM = dict(env_id="RlmanPickRail-v1", demo_reset_prob=1.0, demo_curriculum=True, curriculum_hold=95,
                  curriculum_judge="end", curriculum_final_prob=0.3)
"""Every episode on a demo curriculum, judged at its end; its episodes keep the task's 100 steps
(5 + 95), so epochs count as usual."""


@pytest.mark.parametrize("algo,total,kill_epoch,settings", [("ddpg_her", 600, 2, {**CURRICULUM, "keep_best": True}),
                                                             ("dagger", 400, 2, {})],
                         ids=["ddpg_her_curriculum", "dagger"])
def test_resume_after_kill(tmp_path, capsys, request, algo, total, kill_epoch, settings):
    settings = dict(settings)
    if settings.get("demo_curriculum"):
        settings["demos"] = str(request.getfixturevalue("pick_demos"))
    config = write_config(tmp_path, algo=algo, **{"env_id": "RlmanReachTarget-v1", **settings}, learning_starts=100)
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "baselines.train", "--config", str(config), "--out", str(out), "--no-progress",
           *sets(f"total_steps={total}")]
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
    tb_before = {p.name for p in (out / "tb").rglob("events.out.tfevents*")}
    # without --resume the folder is refused, with it the run continues from the checkpoint; nor is a
    # resume with other settings than the run's own
    with pytest.raises(SystemExit, match="pass --resume to continue it"):
        train(config, out, f"total_steps={total}")
    with pytest.raises(SystemExit, match=re.escape("learning_starts (100, here 99)")):
        train(config, out, f"total_steps={total}", "learning_starts=99", extra=["--resume"])
    capsys.readouterr()
    train(config, out, f"total_steps={total}", extra=["--resume"])
    printed = capsys.readouterr().out
    assert f"resumed {out} at epoch {at_kill['epoch']}, {at_kill['finished_steps']} env steps" in printed
    if settings.get("demo_curriculum"):  # the start curriculum comes back with the checkpoint
        assert "curriculum restored: starts [5] steps before the demos' ends" in printed
    rows, summary = check_outputs(out, total)
    if settings.get("keep_best"):  # the best epoch test so far came through the kill with the checkpoint
        best = max(rows, key=lambda r: (float(r["success_at_end"]), -float(r["fail_once"]), int(r["epoch"])))
        assert summary["kept_best"]["epoch"] == int(best["epoch"]) and (out / "last_model.zip").is_file()
    if settings.get("demo_curriculum"):
        # every training episode's outcome is there, those before the kill included (no window of 20 closed)
        assert summary["curriculum"][0]["back"] == 5 and len(summary["curriculum"][0]["outcomes"]) == total // 100
        # and a finished run continued to more steps carries its curriculum on too
        train(config, tmp_path / "longer", f"total_steps={total + 100}", extra=["--continue-from", out])
        assert "curriculum restored: starts [5]" in capsys.readouterr().out
        longer = json.loads((tmp_path / "longer" / "summary.json").read_text())
        assert len(longer["curriculum"][0]["outcomes"]) == total // 100 + 1
    assert summary["wall_time_s"] >= at_kill["wall_time_s"]
    # the resumed part's TensorBoard log is in the moved folder, and nothing was written to the old one
    assert {p.name for p in (out / "tb").rglob("events.out.tfevents*")} - tb_before
    assert not killed.exists()
    train(config, out, f"total_steps={total}", extra=["--resume"])  # a finished run is left alone
    assert "finished already" in capsys.readouterr().out


CONTINUE_CASES = {
    # the state DDPG (SB3's HER buffer) and the image DQN, whose replay buffer class is its own
    "ddpg_her": dict(algo="ddpg_her", env_id="RlmanReachTarget-v1", learning_starts=100),  # HER: >= an episode
    "dqn_image": dict(algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", reward_mode="dense", learning_starts=50,
                      views="two_views", cnn="keypoints", net_arch=[32], batch_size=16, aux_weight=10, aux_parts=["offset", "pixels"]),
}


@pytest.mark.parametrize("case", list(CONTINUE_CASES))
def test_continue_a_finished_run_to_more_steps(tmp_path, capsys, case):
    """--continue-from trains a finished run's final model on in a new folder: its epochs first,
    then new ones to total_steps; a run of other settings, an unfinished one or too few steps are refused."""
    settings = CONTINUE_CASES[case]
    config = write_config(tmp_path, **settings)
    learning_starts = settings["learning_starts"]
    first = tmp_path / "first"
    proc = subprocess.run([sys.executable, "-m", "baselines.train", "--config", str(config), "--out", str(first), "--no-progress",
                           *sets("total_steps=200")], cwd=REPO, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]  # the command line's model; continued in-process
    first_rows, first_summary = check_outputs(first, 200)
    capsys.readouterr()
    train(config, tmp_path / "longer", "total_steps=400", "label=longer", extra=["--continue-from", first])
    assert f"continuing {first} at epoch 2, 200 env steps" in capsys.readouterr().out
    rows, summary = check_outputs(tmp_path / "longer", 400)
    assert rows[:2] == first_rows  # the first run's epochs, then the new ones
    assert summary["label"] == "longer" and summary["continued_at_steps"] == 200
    assert summary["continued_from"] == cfgmod.relative(first) and summary["wall_time_s"] > first_summary["wall_time_s"]
    _, first_model, _ = load_run(first)
    _, model, _ = load_run(tmp_path / "longer")
    assert model.learning_starts == 200 + learning_starts  # a new replay buffer, refilled for learning_starts steps after 200
    assert model.replay_buffer is None or model.replay_buffer.size() <= 200  # not the first run's buffer
    assert model._n_updates > first_model._n_updates  # it trained after the refill
    # a continued run continues again: refilled for learning_starts steps, not for the saved (shifted) value
    train(config, tmp_path / "longer2", "total_steps=600", extra=["--continue-from", tmp_path / "longer"])
    _, model2, _ = load_run(tmp_path / "longer2")
    assert model2.learning_starts == 400 + learning_starts and model2._n_updates > model._n_updates
    assert check_outputs(tmp_path / "longer2", 600)[0][:4] == rows
    if case == "ddpg_her":
        # a stage may change what shapes the training reward (STAGE_KEYS), and records it
        train(config, tmp_path / "tighter", "total_steps=400", "reward_threshold=0.002", extra=["--continue-from", first])
        assert yaml.safe_load((tmp_path / "tighter" / "config.yaml").read_text())["reward_threshold"] == 0.002
        check_outputs(tmp_path / "tighter", 400)
    gamma = yaml.safe_load((first / "config.yaml").read_text())["gamma"]
    for items, src, message in [(["total_steps=400", "gamma=0.5"], first, f"gamma ({gamma}, here 0.5)"),
                                (["total_steps=200"], first, "trained 200 env steps already"),
                                (["total_steps=400"], tmp_path / "nothing", "not a finished run")]:
        with pytest.raises(SystemExit, match=re.escape(message)):  # refused before anything runs
            train(config, tmp_path / "refused", *items, extra=["--continue-from", src])
        assert not (tmp_path / "refused" / "metrics.csv").exists()


# ------------------------------------------------------------------ sweep, evaluate, report
def test_sweep_stages_ray_evaluate_and_report(tmp_path):
    """A grid of two configs, the second a stage that continues the first: locally with two jobs
    (the first waits for nothing), then on a local Ray instance; evaluate and the report read it."""
    from baselines import report, sweep
    from baselines.evaluate import STRIP_FRAMES, STRIP_HEIGHT
    from baselines.evaluate import main as evaluate

    base = write_config(tmp_path, "a.yaml", algo="ddpg_her", env_id="RlmanReachTarget-v1", label="a", seeds=[0, 1],
                        total_steps=200, learning_starts=100, epoch_episodes=1, eval_episodes=1, final_eval_episodes=2)
    stage = write_config(tmp_path, "b.yaml", extends="a.yaml", label="b", continue_from_label="a", total_steps=300)
    root = tmp_path / "runs"
    grid = ["--configs", str(base), str(stage), "--root", str(root)]
    results = sweep.main([*grid, "--seeds", "0", "--jobs", "2"])
    assert [Path(r["out"]).parent.parent.name for r in results] == ["a", "b"] and all(r["finished"] for r in results)
    b0 = root / "RlmanReachTarget-v1" / "b" / "default-full" / "seed0"
    rows, summary = check_outputs(b0, 300)
    assert summary["continued_at_steps"] == 200
    # Ray: a local instance runs the grid's remaining runs (seed 1 of both) as Ray tasks
    ray = subprocess.run([sys.executable, "-m", "baselines.sweep", *grid, "--ray", "local"], cwd=REPO, capture_output=True,
                         text=True, timeout=400)
    assert ray.returncode == 0, ray.stdout + ray.stderr
    assert "2 runs to do" in ray.stdout and "2 finished already" in ray.stdout
    again = sweep.main(grid)
    assert again == [] or not any(r for r in again)
    evaluate([str(b0), "--episodes", "2", "--video", "1", "--failure-videos", "2", "--volume", "test", "--out", str(tmp_path / "ev")])
    ev = json.loads((tmp_path / "ev" / "eval.json").read_text())
    episodes = read_csv(tmp_path / "ev" / "episodes.csv")
    assert ev["volume"] == "test" and ev["eval_episodes"] == 2 and len(episodes) == 2
    # how each episode ended: the task's scalar info at the last step, the final distance among them
    assert all(abs(float(r["end_tool_to_goal_dist"]) - float(r["final_distance"])) < 1e-4 for r in episodes)
    video = Path(ev["videos"][0])
    assert video.is_file() and video.stat().st_size > 10_000
    # the failure videos are the failed episodes' (a 300-step policy fails its test episodes), each with its strip
    failed = [int(r["seed"]) for r in episodes if r["success_at_end"] == "False"]
    assert failed, "expected the 300-step policy to fail a test episode"
    assert [Path(v).name for v in ev["failure_videos"]] == [f"video_{s}.mp4" for s in failed]
    for s in failed:
        strip = cv2.imread(str(tmp_path / "ev" / f"strip_{s}.png"))
        assert strip is not None and strip.shape[0] == STRIP_HEIGHT and strip.shape[1] > STRIP_FRAMES * STRIP_HEIGHT / 2


def test_sweep_generates_demos_matched_to_the_preset_and_training_volume(tmp_path):
    from baselines import sweep

    config = write_config(tmp_path, algo="ddpg_her", env_id="RlmanReachRail-v1", label="demos", seeds=[0], total_steps=200,
                          learning_starts=100, demos="demos/RlmanReachRail-v1/scripted/trajectory.h5", demo_reset_prob=0.5,
                          epoch_episodes=1, eval_episodes=1, final_eval_episodes=2)
    root = tmp_path / "runs"
    results = sweep.main(["--configs", str(config), "--presets", "E2", "--volumes", "train", "--eval-volume", "test",
                          "--demo-episodes", "2", "--root", str(root)])
    assert all(r["finished"] for r in results)
    demos = root / "_demos" / "RlmanReachRail-v1" / "E2-train" / "trajectory.h5"
    meta = json.loads(demos.with_suffix(".json").read_text())
    assert meta["env_info"]["env_kwargs"]["volume"] == "train" and meta["env_info"]["env_kwargs"]["randomization"] == "E2"
    assert len(meta["episodes"]) == 2
    run = root / "RlmanReachRail-v1" / "demos" / "E2-train" / "seed0"
    saved = yaml.safe_load((run / "config.yaml").read_text())
    assert cfgmod.repo_path(saved["demos"]) == demos and saved["demo_reset_prob"] == 0.5 and saved["randomization"] == "E2"
    check_outputs(run, 200)
    assert json.loads((run / "summary.json").read_text())["eval_volume"] == "test"


def test_a_bad_config_stops_the_sweep_before_any_run(tmp_path, capsys):
    from baselines import sweep

    good = write_config(tmp_path, "good.yaml", algo="ppo", env_id="RlmanReachRail-v1")
    bad = write_config(tmp_path, "bad.yaml", algo="ppo", env_id="RlmanReachRail-v1", lr=-3.0)
    with pytest.raises(SystemExit, match=r"error: .*bad.yaml: lr: -3.0 must be > 0"):
        sweep.main(["--configs", str(good), str(bad), "--root", str(tmp_path / "runs")])
    assert not (tmp_path / "runs").exists()


def test_the_committed_report_is_what_the_committed_runs_give():
    from baselines import report

    assert report.main(["--check"]) == 0


def test_the_report_refuses_runs_whose_config_has_changed_since(tmp_path):
    """A committed row's run copied under another root reports as it is; the same run with a
    budget its config no longer gives stops the report, naming the run and the setting."""
    from baselines import report

    rel = Path("RlmanReachTarget-v1") / "ppo" / "default-full" / "seed0"
    run = tmp_path / rel
    shutil.copytree(REPO / "results" / "runs" / rel, run, ignore=shutil.ignore_patterns("*.zip", "tb"))
    rows = [r for r in report.load_rows(tmp_path) if r["runs"]]
    assert [(r["cfg"].label, len(r["runs"])) for r in rows] == [("ppo", 1)]
    saved = yaml.safe_load((run / "config.yaml").read_text())
    (run / "config.yaml").write_text(yaml.safe_dump(dict(saved, total_steps=saved["total_steps"] // 2)))
    with pytest.raises(report.ConfigDrift, match=re.escape(f"{run}: trained with total_steps {saved['total_steps'] // 2} "
                                                          f"(config: {saved['total_steps']})")):
        report.load_rows(tmp_path)


def _target_row(label, n, iqm, fail=0.0, gap=None, steps=60000, wall=30.0, volume="full", eval_volume="full", preset="default"):
    """A report row and its statistics (report.stats' keys) without runs on disk."""
    from types import SimpleNamespace

    cfg = SimpleNamespace(env_id="RlmanPickPlaceRail-v1", algo="ddpg_her", label=label, demos="demos/x.h5", obs_mode="state",
                          volume=volume, eval_volume=eval_volume)
    s = dict(n=n, iqm=iqm, mean=iqm, fail=fail, gap=gap, env_steps=steps, wall_min=wall, ci=(iqm - 0.1, iqm) if n >= 3 else None)
    return dict(cfg=cfg, preset=preset, stats=s)


def test_targets_judge_the_best_row_with_the_seeds_within_the_budget(tmp_path):
    """A target is met only by a row with enough seeds within its budget; a miss says by how
    much, and with no such row the verdict names what keeps the nearest row out."""
    from baselines import targets

    t = dict(task="RlmanPickPlaceRail-v1", method="m", algo=["ddpg_her"], demos=True, success=0.95, max_fail=0.05,
             max_steps=60000, max_wall_min=120, preset="default", volume="full", eval_volume="full")
    stats = lambda r: r["stats"]  # noqa: E731
    few_seeds, over_budget = _target_row("few", 2, 1.0), _target_row("long", 4, 1.0, steps=90000)
    slow, short = _target_row("slow", 4, 1.0, wall=300.0), _target_row("short", 4, 0.91)
    v = targets.judge(t, [few_seeds, over_budget, slow, short], stats, 4)
    assert (v["status"], v["row"]["cfg"].label, v["why"]) == ("missed", "short", ["IQM 0.91 < 0.95, missed by 0.04"])
    v = targets.judge(t, [short, _target_row("good", 4, 0.96)], stats, 4)
    assert (v["status"], v["row"]["cfg"].label) == ("met", "good")
    # of two rows with one IQM the higher mean is judged, whichever comes first
    spread, steady = _target_row("spread", 4, 0.71), _target_row("steady", 4, 0.71)
    spread["stats"]["mean"], steady["stats"]["mean"] = 0.68, 0.7125
    for rows in ([spread, steady], [steady, spread]):
        assert targets.judge(t, rows, stats, 4)["row"]["cfg"].label == "steady"
    v = targets.judge(t, [_target_row("crashes", 4, 0.97, fail=0.2)], stats, 4)
    assert (v["status"], v["why"]) == ("missed", ["fail rate 0.20 > 0.05, missed by 0.15"])
    v = targets.judge(t, [few_seeds, slow], stats, 4)
    assert (v["status"], v["row"]["cfg"].label, v["why"]) == ("no row", "slow", ["300 min a run > 120"])
    assert targets.judge(t, [few_seeds], stats, 4)["why"] == ["2 of 4 seeds"]
    # a row-only target (the PPO and SAC baselines) wants the whole budget, whatever the success
    row_only = {k: v for k, v in t.items() if k not in ("success", "max_fail")}
    assert targets.judge(row_only, [_target_row("zero", 4, 0.0)], stats, 4)["status"] == "row"
    assert targets.judge(row_only, [_target_row("part", 4, 0.5, steps=20000)], stats, 4)["why"] == ["20k steps of the 60k budget"]
    # the split target judges only its preset's train -> test rows, and its gap
    split = dict(t, preset="E2", volume="train", eval_volume="test", max_gap=0.05)
    rows = [_target_row("full", 4, 1.0, preset="E2"), _target_row("split", 4, 0.97, gap=0.08, preset="E2", volume="train", eval_volume="test")]
    v = targets.judge(split, rows, stats, 4)
    assert (v["row"]["cfg"].label, v["why"]) == ("split", ["gap 0.08 > 0.05, missed by 0.03"])


def test_every_committed_target_covers_a_committed_config(tmp_path):
    """A target that matches no config (a typo in its task, algorithm or preset) would judge
    nothing; a targets file with an unknown key or a bad threshold is an error that names it."""
    from baselines import report, targets

    min_seeds, committed = targets.load()
    assert min_seeds == 4 and len(committed) >= 20
    rows = report.load_rows(tmp_path)  # every reported config, no runs
    for t in committed:
        assert any(targets.matches(t, r) for r in rows), f"no config for the target {t}"
    bad = tmp_path / "targets.yaml"
    bad.write_text("targets:\n  - {task: RlmanPickRail-v1, method: m, max_steps: 1000, succes: 0.9}\n")
    with pytest.raises(targets.TargetError, match=r"target 1 \(RlmanPickRail-v1, m\): unknown keys \['succes'\]"):
        targets.load(bad)
    bad.write_text("targets:\n  - {task: RlmanPickRail-v1, method: m, max_steps: 1000, success: 95}\n")
    with pytest.raises(targets.TargetError, match=r"success 95 must lie in \[0, 1\]"):
        targets.load(bad)


def test_iqm_and_bootstrap():
    from baselines.evaluation import bootstrap_ci, iqm

    assert iqm([0, 1, 2, 3, 4, 5, 6, 100]) == pytest.approx(3.5)  # the middle half: 2, 3, 4, 5
    lo, hi = bootstrap_ci([0.9, 0.95, 1.0, 0.85])
    assert 0.85 <= lo <= hi <= 1.0


# ------------------------------------------------------------------ the algorithms' parts
def test_aux_replay_buffer_hands_out_the_sampled_rows_aux_values():
    """AuxReplayBuffer keeps info[aux_key] of each transition and gives the sampled rows' values
    with the batch; a missing key is an error that names it."""
    import gymnasium as gym

    from baselines.algos.dqn_image import AuxReplayBuffer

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
    from baselines.wrappers import ToolToGoalInfo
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
    from baselines.algos.dqn_image import PIXEL_MAP_SIGMA_CELLS, keypoint_map_kl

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
    assert loss.item() > 5.0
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
    """aux_parts with pixels: obs_aux_target ends with the frame positions of the target and the
    tool tip in each view (EndoscopeGreyWrapper.frame_coords) of the frame the step was chosen
    on, after the regressed parts whatever the order asked for."""
    from baselines.wrappers import DiscreteStepActions, ToolToGoalInfo
    from rlman_ms.learning import make_env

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
    """aux_pretrain_expert 1: the pretraining frames follow the scripted expert from random tool
    starts, so within an episode the tool-to-target distance never grows (the expert's step, or
    stay, leaves the tip nearest the target) and falls by the walk; the frames are the run's
    observations (two views, channels first) beside their read-out targets."""
    from baselines.algos import dqn_image
    from baselines.run import Run

    cfg = cfgmod.load(write_config(tmp_path, algo="dqn_image", env_id="RlmanReachTarget-v1", obs_mode="image", views="two_views"))
    run = Run(cfg, out=tmp_path / "run")
    walk = dqn_image.AUX_EXPERT_STEPS_PER_EPISODE
    frames, targets = dqn_image.collect_aux_frames(run, walk + 10, 0, ["offset", "tool"], expert_prob=1.0, progress=False)
    assert frames.shape == (walk + 10, 2, 64, 64) and frames.dtype == np.uint8 and targets.shape == (walk + 10, 6)
    dist = np.linalg.norm(targets[:, :3], axis=1)  # / omega
    for episode in (dist[:walk], dist[walk:]):
        assert np.all(np.diff(episode) < 0.01)  # never farther by more than 0.5 mm of tracking
    assert dist[walk - 1] < max(dist[0] - 0.3, 0.06)  # 15 mm nearer, or within 3 mm
    assert not np.array_equal(frames[0], frames[walk])  # a new start


def test_discrete_reach_expert_ends_on_the_target():
    """The image DQN's expert on the 7 discrete steps walks the 2.5 mm lattice to the target:
    every episode, from random starts, ends within 3 mm."""
    from baselines.wrappers import DiscreteStepActions, discrete_expert_action
    from rlman_ms.learning import make_env

    env = DiscreteStepActions(make_env("RlmanReachTarget-v1", "state", randomization=["tool_pos", "target"],
                                       control_mode="pd_ee_delta_pos"), 0.5)
    for seed in range(5):
        env.reset(seed=seed)
        for _ in range(100):
            _, _, _, _, info = env.step(discrete_expert_action(env))
        assert info["success"] and info["tool_to_goal_dist"] < 0.003, seed
    env.close()


def test_binary_jaw_turns_a_partial_jaw_command_into_a_full_close():
    """A jaw command of -0.35 (what a failed PickPlaceRail policy held at the grasp site) leaves
    the jaws a third open; through BinaryJawActions it closes them, and any command from 0 up
    opens them fully. The arm's part of the action passes unchanged."""
    from baselines.wrappers import BinaryJawActions
    from rlman_ms.learning import make_env

    def jaw_after(env, command):
        env.reset(seed=0)
        for _ in range(15):
            _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, command], dtype=np.float32))
        return float(info["jaw_opening"])

    plain = make_env("RlmanPickRail-v1", "state")
    switched = BinaryJawActions(make_env("RlmanPickRail-v1", "state"))
    assert 0.2 < jaw_after(plain, -0.35) < 0.45
    assert jaw_after(switched, -0.35) < 0.05 and jaw_after(switched, 0.0) > 0.9
    arm = np.array([0.3, -0.2, 0.1], np.float32)
    np.testing.assert_array_equal(switched.action(np.append(arm, np.float32(-0.01))), np.append(arm, np.float32(-1.0)))
    for env in (plain, switched):
        env.close()


def test_a_run_recorded_before_a_setting_existed_loads_and_resumes_with_its_default(tmp_path):
    """A run folder whose config.yaml predates a key (binary_jaw, keypoint_stride) reads that key at
    its default, so the run loads, and --resume of the same config finds no difference."""
    cfg = cfgmod.load(write_config(tmp_path, algo="ddpg_her", env_id="RlmanReachRail-v1"))
    record = cfgmod.to_record(cfg)
    del record["binary_jaw"]
    saved = tmp_path / "config.yaml"
    saved.write_text(yaml.safe_dump(record))
    assert cfgmod.read_saved(saved)["binary_jaw"] is False
    assert cfgmod.differ(cfg, cfgmod.read_saved(saved)) == ""
    assert "binary_jaw" in cfgmod.differ(cfg, {**record, "binary_jaw": True})


def test_a_fail_ends_training_and_test_episodes():
    """fail_ends_episode ends a training episode at a collision (not otherwise); evaluate() ends a
    test episode at its first fail and counts it unsuccessful."""
    from baselines.evaluation import evaluate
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

    rows = evaluate(lambda obs: drive(envs[-1].unwrapped), make, 1, seed_base=0)
    assert rows[0]["steps"] < 60 and rows[0]["fail_once"] and rows[0]["fail_at_end"] and not rows[0]["success_at_end"]


def test_demo_state_tests_start_where_asked_and_judge_the_last_step(pick_demos):
    """evaluate_from_demo_states: a start one step before a demo's end has the rail lifted, so a
    policy that holds still with the jaws closed ends on the goal and one that opens them drops it;
    a start from the demo's initial state (back past its length) leaves the whole pick to do."""
    from baselines.evaluation import evaluate_from_demo_states
    from rlman_ms.demos import load_trajectories
    from rlman_ms.learning import make_env

    with load_trajectories(pick_demos) as traj:
        lengths = [len(traj.episode(i)["actions"]) for i in range(len(traj))]
    env = make_env("RlmanPickRail-v1", "goal", ignore_terminations=True)  # as Run.make_one: success does not end it
    n = env.action_space.shape[0]
    hold = lambda obs: np.r_[np.zeros(n - 1), -1.0].astype(np.float32)  # arm still, jaws closed
    drop = lambda obs: np.r_[np.zeros(n - 1), 1.0].astype(np.float32)  # arm still, jaws open
    kept = evaluate_from_demo_states(hold, env, pick_demos, [1, 500], 3, hold=10, seed_base=0)
    dropped = evaluate_from_demo_states(drop, env, pick_demos, [1], 3, hold=10, seed_base=0)
    with pytest.raises(ValueError, match="back must be a whole number"):
        evaluate_from_demo_states(hold, env, pick_demos, [0], 1, hold=10)
    env.close()
    for rows in (kept, dropped):
        for r in rows:
            assert r["start_step"] == (0 if r["back"] == 500 else lengths[r["demo"]] - 1), r
            assert r["steps"] == (100 if r["back"] == 500 else 11), r  # back + hold, at most the task's limit
    assert [r["success_at_end"] for r in kept] == [True] * 3 + [False] * 3, kept
    assert not any(r["success_at_end"] for r in dropped), dropped


def test_ddpg_values_a_fail_as_an_absorbing_failure():
    from baselines.algos.ddpg_her import DDPGDemo

    r = torch.tensor([[-1.0], [-1.0], [0.0], [-1.0]])
    done = torch.tensor([[0.0], [1.0], [0.0], [0.0]])
    next_q = torch.tensor([[-10.0], [-3.0], [5.0], [-80.0]])
    target = DDPGDemo.td_target(r, done, next_q, 0.98)
    assert torch.allclose(target, torch.tensor([[-10.8], [-50.0], [0.0], [-50.0]]))  # clipped to [-50, 0]
    # with a collision penalty of 4 a step can cost 5: the clip widens to [-250, 0]
    r[3] = -5.0
    target = DDPGDemo.td_target(r, done, next_q, 0.98, reward_min=-5.0)
    assert torch.allclose(target, torch.tensor([[-10.8], [-250.0], [0.0], [-83.4]]))


def record_td_floors(monkeypatch) -> list:
    """The reward_min of every critic target DDPGDemo computes (the TD clip's floor), as it runs."""
    from baselines.algos.ddpg_her import DDPGDemo

    floors = []
    original = DDPGDemo.td_target
    monkeypatch.setattr(DDPGDemo, "td_target", staticmethod(
        lambda r, d, q, gamma, reward_min=-1.0: (floors.append(reward_min), original(r, d, q, gamma, reward_min))[1]))
    return floors


def trained_and_tested_goal_envs(cfg, out):
    """A ddpg_her run's training venv, its first env's GoalEnvWrapper and the tests' env."""
    from baselines.algos.ddpg_her import configure_envs
    from baselines.run import Run
    from rlman_ms.learning import GoalEnvWrapper

    run = Run(cfg, out=out)
    configure_envs(run)
    venv = run.make_venv(seed=0)
    trained = venv.envs[0]
    while not isinstance(trained, GoalEnvWrapper):
        trained = trained.env
    return venv, trained, run.make_one()


def test_ddpg_collision_penalty_reaches_the_training_envs_and_the_clip(tmp_path, monkeypatch):
    """collision_penalty: the training envs (and with them HER's relabelling and the demo buffer)
    charge it, the test envs do not, and the critic's targets are clipped to what it allows.
    obstacle_fine_scale: the obstacle offset features reach every env, the tests' too, and the
    saved policy takes them. her_keep_conditions: the run's HER keeps the goal's conditions, in
    the her_keep_share asked.
    obstacle_shield (and its climb): every env acts through the safety
    layer, and a test with obstacle_shield 0 (baselines.evaluate --obstacle-shield 0) acts without it."""
    from baselines.run import Run
    from rlman_ms.learning import make_env

    floors = record_td_floors(monkeypatch)
    out = tmp_path / "run"
    config = write_config(tmp_path, algo="ddpg_her", env_id="RlmanPickPlaceRailObstacles-v1", learning_starts=100,
                          collision_penalty=4.0, obstacle_fine_scale=0.01, obstacle_shield=0.002, obstacle_shield_climb=True,
                          her_keep_conditions=True, her_keep_share=0.5, net_arch=[32, 32])
    train(config, out, "total_steps=200")
    assert floors and set(floors) == {-5.0}
    cfg, model, _ = load_run(out)
    from baselines.algos.ddpg_her import ConditionKeepingHerBuffer
    assert type(model.replay_buffer) is ConditionKeepingHerBuffer and model.replay_buffer.flags_from == 3
    assert model.replay_buffer.keep_share == 0.5
    venv, trained, tested = trained_and_tested_goal_envs(cfg, out)
    assert trained.collision_penalty == 4.0 and tested.collision_penalty == 0.0
    assert trained.obstacle_scale == tested.obstacle_scale == 0.01
    from rlman_ms.wrappers import ObstacleShieldWrapper

    def shield_of(env):
        while not isinstance(env, ObstacleShieldWrapper):
            if not hasattr(env, "env"):
                return None
            env = env.env
        return env.margin, env.climb

    assert shield_of(trained) == shield_of(tested) == (0.002, True)
    cfg.obstacle_shield, cfg.obstacle_shield_climb = 0.0, False
    unshielded = Run(cfg, out=out).make_one()
    assert shield_of(unshielded) is None
    unshielded.close()
    assert model.observation_space["observation"].shape == tested.observation_space["observation"].shape
    plain = make_env("RlmanPickPlaceRailObstacles-v1", "goal", reward_mode="sparse")
    assert tested.observation_space["observation"].shape[0] == plain.observation_space["observation"].shape[0] + 7 * 3 * 3
    plain.close()
    venv.close()
    tested.close()
    from baselines.evaluate import main as evaluate
    ev = evaluate([str(out), "--episodes", "1", "--video", "0", "--obstacle-shield", "0", "--out", str(tmp_path / "ev")])
    assert (ev["obstacle_shield"], ev["obstacle_shield_climb"]) == (0.0, False)
    with pytest.raises(SystemExit, match="--obstacle-shield-climb changes the safety layer"):
        evaluate([str(out), "--episodes", "1", "--video", "0", "--obstacle-shield", "0", "--obstacle-shield-climb"])


def test_ddpg_other_post_penalty_reaches_the_training_envs_and_every_goal(tmp_path, monkeypatch):
    """other_post_penalty: the training envs (and with them HER and the demo buffer) charge it and
    clip the critic's targets to it; every env, the tests' too, has the not_other_post condition
    in its goals, so the saved policy reads goals of the same shape, and evaluate.py runs it."""
    floors = record_td_floors(monkeypatch)
    out = tmp_path / "run"
    config = write_config(tmp_path, algo="ddpg_her", env_id="RlmanPickPlaceRail-v1", learning_starts=100,
                          other_post_penalty=1.0, net_arch=[32, 32])
    train(config, out, "total_steps=200")
    assert floors and set(floors) == {-2.0}
    cfg, model, _ = load_run(out)
    venv, trained, tested = trained_and_tested_goal_envs(cfg, out)
    assert trained.other_post_penalty == 1.0 and tested.other_post_penalty == 0.0
    assert trained.condition_names == tested.condition_names == ("grasped_at_site", "not_other_post")
    assert model.observation_space["achieved_goal"].shape == tested.observation_space["achieved_goal"].shape == (5,)
    venv.close()
    tested.close()
    from baselines.evaluate import main as evaluate
    ev = evaluate([str(out), "--episodes", "1", "--video", "0", "--out", str(tmp_path / "ev")])
    assert ev["eval_episodes"] == 1


def test_her_keep_conditions_relabels_the_goal_point_only():
    """her_keep_conditions: a rail carried by another post than its grasp site (grasped_at_site
    0 all episode) meets some of plain HER's relabelled goals, which copy that 0, and none of the
    condition-keeping ones, which still ask for 1; an episode held at the site meets both's.
    her_keep_share 0.5: about half the relabelled goals keep the conditions, drawn per goal, and
    the carry by another post meets only those that copy the future's flags."""
    from types import SimpleNamespace

    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.vec_env import DummyVecEnv

    from baselines.algos.ddpg_her import ConditionKeepingHerBuffer, her_buffer
    from rlman_ms.learning import make_env

    venv = DummyVecEnv([lambda: make_env("RlmanPickPlaceRail-v1", "goal", reward_mode="sparse")])
    cfg = lambda keep, share=1.0: SimpleNamespace(n_sampled_goal=4, her_keep_conditions=keep, her_keep_share=share)
    cls, kwargs = her_buffer(cfg(True), venv)
    assert cls is ConditionKeepingHerBuffer and kwargs["flags_from"] == 3  # point (3), then grasped_at_site
    assert kwargs["keep_share"] == 1.0
    assert her_buffer(cfg(False), venv)[0] is HerReplayBuffer
    half_cls, half_kwargs = her_buffer(cfg(True, 0.5), venv)
    assert half_cls is ConditionKeepingHerBuffer and half_kwargs["keep_share"] == 0.5
    with pytest.raises(ValueError, match="keep_share must lie in"):
        cls(10, venv.observation_space, venv.action_space, env=venv, n_envs=1, **dict(kwargs, keep_share=1.5))
    obs_dim = venv.observation_space["observation"].shape[0]
    desired = np.array([0.05, 0.0, 0.02, 1.0], dtype=np.float32)
    met, asked = {}, {}
    for at_site in (0.0, 1.0):
        buffers = {"plain": HerReplayBuffer(100, venv.observation_space, venv.action_space, env=venv, n_envs=1,
                                            n_sampled_goal=4, goal_selection_strategy="future"),
                   "keep": cls(100, venv.observation_space, venv.action_space, env=venv, n_envs=1, **kwargs),
                   "half": half_cls(100, venv.observation_space, venv.action_space, env=venv, n_envs=1, **half_kwargs)}
        for buf in buffers.values():
            for t in range(20):  # the site carried 2 mm a step along x
                achieved = [np.array([0.002 * (t + k), 0.0, 0.02, at_site], dtype=np.float32) for k in (0, 1)]
                obs = [dict(observation=np.zeros((1, obs_dim), np.float32), achieved_goal=a[None], desired_goal=desired[None])
                       for a in achieved]
                buf.add(obs[0], obs[1], np.zeros((1, 4), np.float32), np.array([-1.0]), np.array([t == 19]),
                        [{"TimeLimit.truncated": t == 19}])
        np.random.seed(0)
        for name, buf in buffers.items():
            batch = buf.sample(400)
            relabelled = (batch.observations["desired_goal"][:, :3] != torch.as_tensor(desired[:3])).any(dim=1)
            assert relabelled.float().mean() > 0.5  # HER's 4 of 5
            flags = batch.observations["desired_goal"][relabelled, 3]
            asked[name, at_site] = float((flags == 1.0).float().mean())
            met[name, at_site] = int((batch.rewards[relabelled] == 0).sum())
            if at_site == 0.0:  # a met goal is one that copied the 0
                assert (flags[batch.rewards[relabelled][:, 0] == 0] == 0.0).all()
    assert asked["keep", 0.0] == 1.0 and asked["plain", 0.0] == 0.0
    assert 0.4 < asked["half", 0.0] < 0.6
    assert met["plain", 0.0] > 20 and met["keep", 0.0] == 0
    assert 0.25 * met["plain", 0.0] < met["half", 0.0] < 0.75 * met["plain", 0.0]
    for name in ("plain", "keep", "half"):
        assert met[name, 1.0] > 20
    venv.close()


def test_ddpg_lr_final_decays_the_learning_rate_over_the_run(tmp_path):
    """lr_final: the actor's and the critic's learning rate fall linearly from lr to lr_final
    over total_steps; without it they stay at lr."""
    out = tmp_path / "decay"
    train(write_config(tmp_path, algo="ddpg_her", env_id="RlmanReachTarget-v1", learning_starts=100, lr=1e-3,
                       lr_final=1e-4, net_arch=[32, 32]), out, "total_steps=300")
    _, model, _ = load_run(out)
    rates = {g["lr"] for opt in (model.actor.optimizer, model.critic.optimizer) for g in opt.param_groups}
    assert len(rates) == 1
    (rate,) = rates
    progress = model._current_progress_remaining  # the progress left at the last update
    assert progress < 0.05 and rate == pytest.approx(1e-4 + progress * 9e-4)
    assert model.lr_schedule(1.0) == pytest.approx(1e-3) and model.lr_schedule(0.5) == pytest.approx(5.5e-4)
    flat = tmp_path / "flat"
    train(write_config(tmp_path, "flat.yaml", algo="ddpg_her", env_id="RlmanReachTarget-v1", learning_starts=100,
                       lr=1e-3, net_arch=[32, 32]), flat, "total_steps=300")
    _, model, _ = load_run(flat)
    assert {g["lr"] for g in model.actor.optimizer.param_groups} == {1e-3}


def test_keep_best_tests_and_saves_the_best_epochs_policy(tmp_path, monkeypatch):
    """keep_best: the final test and final_model.zip take the epoch whose test had the most
    successes (then the fewest fails, the later of equals); last_model.zip is the last policy.
    The epoch tests' success and fail counts are scripted here (a 600-step run succeeds at
    nothing); their distances are the policies' own, and the saved models reproduce them."""
    from baselines.evaluate import main as evaluate_main
    from baselines.evaluation import EVAL_SEED_BASE, evaluate, summarise
    from baselines.run import Run

    script = {1: (0.0, 0.0), 2: (0.5, 0.0), 3: (0.5, 0.0), 4: (0.0, 0.0), 5: (0.5, 0.5), 6: (0.0, 0.0)}
    real_row = Run._test_row

    def scripted_row(self, model, venv):
        row = real_row(self, model, venv)
        row["success_at_end"], row["fail_once"] = script[row["epoch"]]
        return row

    monkeypatch.setattr(Run, "_test_row", scripted_row)
    out = tmp_path / "best"
    train(write_config(tmp_path, algo="ddpg_her", env_id="RlmanReachTarget-v1", learning_starts=100, net_arch=[32, 32],
                       keep_best=True), out, "total_steps=600", "eval_episodes=2")
    rows = read_csv(out / "metrics.csv")
    summary = json.loads((out / "summary.json").read_text())
    # epoch 3 ties epoch 2 and trained longer; epoch 5 has as many successes but a fail
    assert summary["kept_best"] == dict(epoch=3, env_steps=300, success_at_end=0.5, fail_once=0.0)
    assert not (out / "checkpoint").exists() and (out / "last_model.zip").is_file()

    cfg, final_model, final_norm = load_run(out)
    _, last_model, last_norm = load_run(out, last=True)
    probe = Run(cfg, out=out)

    def epoch_test(model, norm):  # the epoch tests' episodes (their seeds), as the run ran them
        return summarise(evaluate(lambda o: model.predict(norm.normalize_obs(o), deterministic=True)[0],
                                  probe.make_one, 2))["final_distance"]

    best_row, last_row = rows[2], rows[5]
    assert float(best_row["final_distance"]) != pytest.approx(float(last_row["final_distance"]), abs=1e-5)
    assert epoch_test(final_model, final_norm) == pytest.approx(float(best_row["final_distance"]), abs=1e-5)
    # the last policy is the one after the run's last updates, which follow the last epoch test
    assert epoch_test(last_model, last_norm) == pytest.approx(float(last_row["final_distance"]), abs=0.01)
    assert epoch_test(last_model, last_norm) != pytest.approx(float(best_row["final_distance"]), abs=1e-5)
    # baselines.evaluate --last tests the last policy; a run without keep_best has none
    report = evaluate_main([str(out), "--last", "--episodes", "2", "--seed", str(EVAL_SEED_BASE), "--video", "0", "--out", str(tmp_path / "ev")])
    assert report["policy"] == "last" and report["final_distance"] == pytest.approx(epoch_test(last_model, last_norm), abs=1e-5)
    plain = tmp_path / "plain"
    shutil.copytree(out, plain)
    (plain / "last_model.zip").unlink()
    with pytest.raises(SystemExit, match="no last_model.zip"):
        load_run(plain, last=True)
    # the final test judged the kept policy: its episodes are final_model's
    final_rows = evaluate(lambda o: final_model.predict(final_norm.normalize_obs(o), deterministic=True)[0],
                          probe.make_one, 2, seed_base=2 * EVAL_SEED_BASE)
    assert summary["test"]["final_distance"] == pytest.approx(summarise(final_rows)["final_distance"], abs=1e-5)
    # the epoch tests do not touch the training's random streams: without keep_best and with
    # another number of epoch test episodes, the same seed trains to the same last policy
    no_keep = tmp_path / "no_keep"
    train(write_config(tmp_path, "no_keep.yaml", algo="ddpg_her", env_id="RlmanReachTarget-v1", learning_starts=100,
                       net_arch=[32, 32]), no_keep, "total_steps=600", "eval_episodes=1")
    _, no_keep_model, _ = load_run(no_keep)
    kept, unkept = last_model.policy.state_dict(), no_keep_model.policy.state_dict()
    assert kept.keys() == unkept.keys() and all(torch.equal(kept[k], unkept[k]) for k in kept)


def test_td3_trains_twin_critics_and_targets_the_lower_one(tmp_path, monkeypatch):
    """td3: true (tried on the kidney, results/archive/README.md): two critics, a delayed actor, target
    smoothing, and a TD target taken from the lower of the two target critics."""
    from baselines.algos.ddpg_her import DDPGDemo

    out = tmp_path / "td3"
    train(write_config(tmp_path, algo="ddpg_her", env_id="RlmanReachTarget-v1", learning_starts=100, td3=True), out,
          "total_steps=300")
    check_outputs(out, 300)
    _, model, _ = load_run(out)
    assert model.policy_delay == 2 and model.target_noise_clip == 0.5 and model.target_policy_noise == 0.2
    assert len(model.critic.q_networks) == 2 and len(model.critic_target.q_networks) == 2
    obs = {k: torch.as_tensor(np.stack([space.sample() for _ in range(3)])) for k, space in model.observation_space.spaces.items()}
    actions = torch.zeros(3, model.action_space.shape[0])
    q1, q2 = model.critic(obs, actions)
    assert not torch.allclose(q1, q2)  # two critics, not one twice
    low, high = torch.tensor([[-3.0], [-7.0], [-1.0]]), torch.tensor([[-2.0], [-4.0], [-0.5]])
    monkeypatch.setattr(model, "critic_target", lambda o, a: (high, low) if o is obs else None)
    seen = {}
    monkeypatch.setattr(DDPGDemo, "td_target", staticmethod(lambda r, d, next_q, g, reward_min=-1.0: seen.setdefault("next_q", next_q) + r))
    model._critic_step(obs, obs, actions, torch.zeros(3, 1), torch.zeros(3, 1))
    assert torch.equal(seen["next_q"], low)


def test_q_filter_gates_the_bc_loss_unless_turned_off():
    from baselines.algos.ddpg_her import DDPGDemo

    q_demo, q_pi = torch.tensor([[-5.0], [-9.0], [-2.0]]), torch.tensor([[-6.0], [-4.0], [-2.0]])
    weight, passed = DDPGDemo.bc_weights(q_demo, q_pi)
    assert weight.flatten().tolist() == [1.0, 0.0, 0.0] and torch.equal(weight, passed)  # clone only where demo > policy
    weight, passed = DDPGDemo.bc_weights(q_demo, q_pi, q_filter=False)
    assert weight.flatten().tolist() == [1.0, 1.0, 1.0] and passed.flatten().tolist() == [1.0, 0.0, 0.0]


def test_dagger_executes_the_expert_then_the_policy_and_stores_the_expert_labels(tmp_path, monkeypatch):
    """DAgger: in the first epoch (beta = 1) the expert drives; with beta_decay 0 the policy
    drives from the second on; every stored action is the expert's label at that state, which
    differs from what the (barely trained) policy executed there."""
    from baselines.algos import dagger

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
    train(write_config(tmp_path, algo="dagger", env_id="RlmanReachRail-v1", learning_starts=100, beta_decay=0.0), out,
          "total_steps=300")
    check_outputs(out, 300)
    assert len(steps) == 300
    executed, stored, label, policy = (np.concatenate(x) for x in zip(*steps))
    np.testing.assert_allclose(stored, label, atol=1e-6)  # the action space is [-1, 1]: scaling only rounds
    np.testing.assert_array_equal(executed[:100], label[:100])  # epoch 0: the expert's episode
    np.testing.assert_array_equal(executed[100:], policy[100:])  # beta = 0 afterwards: the policy's
    assert np.abs(executed[100:] - label[100:]).max() > 0.1
    assert json.loads((out / "summary.json").read_text())["algo"] == "dagger"


def test_every_algorithm_module_has_what_the_registry_needs():
    for name in registry.ALGORITHMS:
        module = registry.get(name)
        for attr in ("PARAMS", "OFF_POLICY", "check", "kind", "load", "wrap_env", "train"):
            assert hasattr(module, attr), (name, attr)
    with pytest.raises(KeyError, match="known are"):
        registry.get("a3c")


def test_the_common_flags_set_config_keys_and_algo_runs_without_a_config(tmp_path):
    """--env-id, --total-steps, --randomization, ... set the keys of the same name; --algo alone
    starts from the algorithm's defaults; the run folder records the resolved config."""
    from baselines.train import main

    out = tmp_path / "ppo"
    summary = main(["--algo", "ppo", "--env-id", "RlmanReachRail-v1", "--total-steps", "200", "--reward-mode", "dense",
                    "--randomization", "grasp_site,rail_pos", "--volume", "train", "--eval-volume", "test",
                    "--out", str(out), "--no-progress", *sets()])
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert (saved["algo"], saved["env_id"], saved["total_steps"], saved["reward_mode"]) == ("ppo", "RlmanReachRail-v1", 200, "dense")
    assert saved["randomization"] == ["grasp_site", "rail_pos"] and (saved["volume"], saved["eval_volume"]) == ("train", "test")
    assert summary["env_steps"] >= 200 and read_csv(out / "metrics.csv") and (out / "final_model.zip").is_file()
    for argv, message in [(["--env-id", "RlmanReachRail-v1"], "give one of --config FILE or --algo NAME"),
                          (["--algo", "ppo"], "env_id is required"),
                          (["--algo", "ppo", "--env-id", "RlmanReachRail-v1", "--volume", "inside"], "volume: 'inside' is not one of")]:
        proc = subprocess.run([sys.executable, "-m", "baselines.train", *argv, "--out", str(tmp_path / "x")], cwd=REPO,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode != 0 and message in proc.stderr, proc.stderr[-1500:]
        assert not (tmp_path / "x").exists()


def test_the_noisy_expert_check_counts_the_experts_success(capsys):
    from baselines.exploration import main, noisy_expert_success

    clean = noisy_expert_success("RlmanReachRail-v1", 0.0, 0.0, 2, progress=False)
    assert clean == dict(success_once=1.0, success_at_end=1.0, fail=0.0)  # the expert itself solves its seeds
    # every action replaced by a uniform random one: the random policy, which does not reach 3 mm
    noisy = noisy_expert_success("RlmanReachRail-v1", 1.0, 0.0, 2, progress=False)
    assert noisy["success_once"] == 0.0
    with pytest.raises(ValueError, match="random_eps must lie in"):
        noisy_expert_success("RlmanReachRail-v1", 1.5, 0.0, 1)
    with pytest.raises(ValueError, match="noise_on must be one of"):
        noisy_expert_success("RlmanReachRail-v1", 0.0, 0.1, 1, noise_on="wrist")
    with pytest.raises(SystemExit):
        main(["--env-id", "RlmanReachRail-v1", "--settings", "0.3"])
    assert "random_eps,noise pairs" in capsys.readouterr().err
