"""A training run: its folder, epoch evaluation, checkpoints, --resume and --continue-from, the
final test and the summary. The algorithms (baselines.algos) build a model and call train().

An epoch is `epoch_episodes` (50) training episodes; after each, `eval_episodes` (20) test
episodes with the deterministic policy on `eval_volume` (fixed seeds, the same every epoch) give
one row of metrics.csv: success_at_end, success_once, fail_once, return, final_distance.
Episodes have the task's fixed length in training and testing (terminations ignored), so
success_at_end asks that the goal is still met at the last step.

Outputs in the run folder: config.yaml (the resolved config), metrics.csv, tb/ (TensorBoard),
checkpoint/ (model, optimiser, replay buffer, observation normaliser, RNG and counters; written
after every epoch, atomically), final_model.zip, final_eval.csv (one row per final test
episode) and summary.json. Paths in them are relative to the repository.

keep_best: the checkpoint also holds the model and normaliser of the best epoch test so far
(most successes at the end, then fewest fails, the later of equals); the final test judges that
policy, final_model.zip is it and last_model.zip the last one. The epoch tests' seeds are
disjoint from the final test's, so the selection does not see the episodes that judge it.
"""
from __future__ import annotations

import csv
import json
import pickle
import random
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Callable, Optional

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize
from tqdm import tqdm

import rlman_ms
from baselines import config as cfgmod
from baselines import registry
from baselines.evaluation import EVAL_SEED_BASE, evaluate, summarise
from baselines.features import goal_policy_kwargs
from rlman_ms.learning import make_env, make_vec_env
from rlman_ms.utils.files import atomic_write_csv, atomic_write_json

CSV_FIELDS = ("epoch", "env_steps", "train_episodes", "wall_time_s", "success_at_end", "success_once", "fail_once",
              "fail_at_end", "return", "final_distance", "eval_episodes")
SUMMARY_FIELDS = {"env_id", "algo", "label", "config_file", "seed", "randomization", "volume", "eval_volume", "reward_mode",
                  "obs_mode", "demos", "env_steps", "epochs", "train_episodes", "wall_time_s", "final", "test",
                  "generalisation_gap", "rlman_ms_version"}
"""summary.json's keys that every run writes (Run.finish); the others are the run's extras."""
BEST_MODEL, BEST_NORM = "best_model.zip", "best_vecnormalize.pkl"
"""keep_best: the best epoch's model and normaliser, in the checkpoint folder."""


class RunError(SystemExit):
    """A run that cannot start as asked (its folder, --resume, --continue-from): one line."""


@dataclass
class Progress:
    """Counters saved with each checkpoint."""
    epoch: int = 0
    train_episodes: int = 0
    wall_time_s: float = 0.0
    finished_steps: int = 0
    extra: dict = field(default_factory=dict)


def max_steps(env_id: str) -> int:
    return int(gym.spec(env_id).max_episode_steps)


class Run:
    """A training run's settings (a resolved config), folder, envs, outputs and checkpoints."""

    def __init__(self, cfg: SimpleNamespace, out=None, *, resume: bool = False, continue_from=None,
                 make_kwargs: Optional[dict] = None, wrap_train_env: Optional[Callable] = None):
        self.cfg = self.args = cfg
        self.algo = registry.get(cfg.algo)
        self.kind = self.algo.kind(cfg)
        self.off_policy = self.algo.OFF_POLICY
        self.resume = resume
        self.continue_from = Path(continue_from) if continue_from else None
        self.make_kwargs = make_kwargs or {}
        self.wrap_env = self.algo.wrap_env(cfg)  # every env of the run
        self.wrap_train_env = wrap_train_env  # the training envs only (e.g. demo-state resets)
        self.train_make_kwargs: dict = {}  # make_env settings of the training envs only (e.g. reward_threshold)
        self.fine_scale = cfg.goal_fine_scale or None
        # every env of the run, the test ones too: they are the policy's inputs
        self.obs_kwargs = {"obstacle_scale": cfg.obstacle_fine_scale} if cfg.obstacle_fine_scale else {}
        if cfg.obstacle_shield:  # the safety layer is part of the controller the policy acts through
            self.obs_kwargs.update(shield_margin=cfg.obstacle_shield, shield_climb=cfg.obstacle_shield_climb)
        if hasattr(self.algo, "goal_env_kwargs"):  # an algorithm's goal settings (e.g. ddpg_her's other_post_penalty)
            self.obs_kwargs.update(self.algo.goal_env_kwargs(cfg))
        self.out = Path(out) if out is not None else cfgmod.default_out(cfg)
        self.ckpt = self.out / "checkpoint"
        self.progress = Progress()
        self._t0 = time.time()
        torch.set_num_threads(max(1, getattr(cfg, "threads", 1)))
        # subnormal floats in the weights or activations slow CPU convolutions several-fold (an
        # image DQN seed ran its updates 6x slower than its siblings); flushing them to zero
        # changes nothing a float32 network can resolve
        torch.set_flush_denormal(True)

    @property
    def progress_bar(self) -> bool:
        return not getattr(self.cfg, "no_progress", False)

    # ---- envs
    def make_one(self, volume: Optional[str] = None, **kw):
        """One env of the run's settings (kw overrides them, e.g. another randomization)."""
        env = make_env(self.cfg.env_id, self.kind, ignore_terminations=True, fine_scale=self.fine_scale,
                       **{**cfgmod.env_kwargs(self.cfg, volume), **self.obs_kwargs, **self.make_kwargs, **kw})
        return self.wrap_env(env) if self.wrap_env else env

    def goal_policy_kwargs(self, **kwargs) -> dict:
        probe = self.make_one()
        out = goal_policy_kwargs(probe, fine_scale=self.fine_scale, **kwargs)
        probe.close()
        return out

    def make_venv(self, seed: int):
        def wrap(env):
            env = self.wrap_env(env) if self.wrap_env else env
            return self.wrap_train_env(env) if self.wrap_train_env else env

        return make_vec_env(self.cfg.env_id, self.cfg.num_envs, self.kind, seed=seed, wrap=wrap, ignore_terminations=True,
                            fine_scale=self.fine_scale, **cfgmod.env_kwargs(self.cfg),
                            **{**self.obs_kwargs, **self.make_kwargs, **self.train_make_kwargs})

    # ---- files
    def prepare(self) -> Optional[str]:
        """Returns 'finished', 'resume' or None (a fresh start); refuses a folder it must not touch."""
        if (self.out / "summary.json").is_file():
            if self.resume:
                return "finished"
            raise RunError(f"{self.out} holds a finished run (summary.json); choose another --out")
        for cand in (self.ckpt, self.out / "checkpoint.old"):
            if (cand / "progress.json").is_file():
                if not self.resume:
                    raise RunError(f"{self.out} holds an unfinished run; pass --resume to continue it or choose another --out")
                self.check_same_settings(self.out, "resume it with its own")
                if cand != self.ckpt:
                    shutil.rmtree(self.ckpt, ignore_errors=True)
                    cand.rename(self.ckpt)
                return "resume"
        if self.out.exists() and any(p.name != "log.txt" for p in self.out.iterdir()) and not self.resume:
            raise RunError(f"{self.out} is not empty; choose another --out")
        if self.continue_from is not None:
            self.check_continue_from()  # refused before the folder is made
        self.out.mkdir(parents=True, exist_ok=True)
        cfgmod.write(self.cfg, self.out / "config.yaml")
        return None

    def check_same_settings(self, folder: Path, advice: str, free=()):
        saved = folder / "config.yaml"
        if saved.is_file():
            text = cfgmod.differ(self.cfg, cfgmod.read_saved(saved), free)
            if text:
                raise RunError(f"{folder} was trained with other settings; {advice}: {text}")

    def check_continue_from(self):
        """--continue-from's run must be finished, shorter than total_steps and of the same settings,
        except the algorithm's STAGE_KEYS: training settings a stage may change, which the
        continued run applies to the envs it makes anew."""
        src = self.continue_from
        missing = [name for name in ("summary.json", "final_model.zip", "config.yaml", "metrics.csv") if not (src / name).is_file()]
        if missing:
            raise RunError(f"--continue-from {src}: not a finished run (no {', '.join(missing)})")
        if src.resolve() == self.out.resolve():
            raise RunError("--continue-from and --out are the same folder: continue into a new --out")
        steps = json.loads((src / "summary.json").read_text())["env_steps"]
        if self.cfg.total_steps <= steps:
            raise RunError(f"--continue-from {src} trained {steps} env steps already: total_steps must be more")
        self.check_same_settings(src, "continue it with the same", free=getattr(self.algo, "STAGE_KEYS", ()))

    def load_progress(self):
        data = json.loads((self.ckpt / "progress.json").read_text())
        self.progress = Progress(**data)
        rng = torch.load(self.ckpt / "rng.pt", weights_only=False)
        random.setstate(rng["python"])
        np.random.set_state(rng["numpy"])
        torch.set_rng_state(rng["torch"])
        # metrics.csv may hold rows written after the checkpoint: drop them
        self._rewrite_csv(self.progress.epoch)

    def take_over(self, src: Path):
        """A --continue-from start: the finished run's counters, extras, metrics.csv and TensorBoard
        log become this run's first part."""
        summary = json.loads((src / "summary.json").read_text())
        # a continued run picks its best among its own epochs (the finished run's best is its final model)
        extra = {k: v for k, v in summary.items() if k not in SUMMARY_FIELDS and k != "kept_best"}
        extra.update(continued_from=cfgmod.relative(src), continued_at_steps=summary["env_steps"])
        self.progress = Progress(epoch=summary["epochs"], train_episodes=summary["train_episodes"],
                                 wall_time_s=summary["wall_time_s"], finished_steps=summary["env_steps"], extra=extra)
        shutil.copyfile(src / "metrics.csv", self.out / "metrics.csv")
        if (src / "tb").is_dir():
            shutil.copytree(src / "tb", self.out / "tb", dirs_exist_ok=True)

    def wall_time(self) -> float:
        return self.progress.wall_time_s + (time.time() - self._t0)

    def _rewrite_csv(self, epochs: int):
        path = self.out / "metrics.csv"
        if not path.is_file():
            return
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if int(r["epoch"]) <= epochs]
        self._write_rows(rows, "w")

    def _write_rows(self, rows, mode="a"):
        path = self.out / "metrics.csv"
        new = mode == "w" or not path.is_file()
        with open(path, mode, newline="") as f:
            w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
            if new:
                w.writeheader()
            w.writerows(rows)

    def save_checkpoint(self, model, venv, best: bool = False):
        """best: this epoch's policy is the best so far (keep_best); otherwise the best one of the
        previous checkpoint comes along into the new one."""
        tmp = self.out / "checkpoint.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        model.save(tmp / "model.zip")
        norm = vec_normalize(venv)
        if self.cfg.keep_best:
            if best:
                model.save(tmp / BEST_MODEL)
                if norm is not None:
                    norm.save(str(tmp / BEST_NORM))
            else:
                for name in (BEST_MODEL, BEST_NORM):
                    if (self.ckpt / name).is_file():
                        shutil.copyfile(self.ckpt / name, tmp / name)
        if self.off_policy and getattr(model, "replay_buffer", None) is not None:
            model.save_replay_buffer(tmp / "replay_buffer.pkl")
        if norm is not None:
            norm.save(str(tmp / "vecnormalize.pkl"))
        torch.save(dict(python=random.getstate(), numpy=np.random.get_state(), torch=torch.get_rng_state()), tmp / "rng.pt")
        curricula = curriculum_states(venv)
        if curricula is not None:
            (tmp / "curriculum.json").write_text(json.dumps(curricula))
        self.progress.wall_time_s = self.wall_time()
        self.progress.finished_steps = int(model.num_timesteps)
        (tmp / "progress.json").write_text(json.dumps(self.progress.__dict__))
        self.progress.wall_time_s, self._t0 = self.progress.wall_time_s, time.time()
        # swap in the new checkpoint; a kill between the renames leaves checkpoint.old complete
        old = self.out / "checkpoint.old"
        shutil.rmtree(old, ignore_errors=True)
        if self.ckpt.exists():
            self.ckpt.rename(old)
        tmp.rename(self.ckpt)
        shutil.rmtree(old, ignore_errors=True)

    # ---- epochs
    def eval_predict(self, model, venv):
        norm = vec_normalize(venv)

        def predict(obs):
            if norm is not None:
                obs = norm.normalize_obs(obs)
            action, _ = model.predict(obs, deterministic=True)
            return action
        return predict

    def _test_row(self, model, venv) -> dict:
        """An epoch test on the test volume, as a metrics.csv row for the current epoch."""
        s = summarise(evaluate(self.eval_predict(model, venv), lambda: self.make_one(self.cfg.eval_volume), self.cfg.eval_episodes))
        return dict(epoch=self.progress.epoch, env_steps=int(model.num_timesteps), train_episodes=self.progress.train_episodes,
                    wall_time_s=round(self.wall_time(), 1), **s)

    def write_start_row(self, model, venv):
        """metrics.csv's epoch-0 row: the test of the policy before its first env step (after
        pretraining); it starts the file, so a restarted fresh run does not repeat it."""
        self._write_rows([self._test_row(model, venv)], mode="w")

    def _beats_best(self, row) -> bool:
        """keep_best: the epoch test `row` has at least the best's successes and, at equal
        successes, at most its fails (a later epoch wins a tie: it trained longer)."""
        best = self.progress.extra.get("kept_best")
        return best is None or (row["success_at_end"], -row["fail_once"]) >= (best["success_at_end"], -best["fail_once"])

    def end_epoch(self, model, venv):
        self.progress.epoch += 1
        row = self._test_row(model, venv)
        self._write_rows([row])
        best = bool(self.cfg.keep_best) and self._beats_best(row)
        if best:
            self.progress.extra["kept_best"] = {k: row[k] for k in ("epoch", "env_steps", "success_at_end", "fail_once")}
        for k in ("success_at_end", "success_once", "fail_once", "return", "final_distance"):
            model.logger.record(f"eval/{k}", row[k])
        model.logger.record("time/epoch", self.progress.epoch)
        curricula = curriculum_states(venv)
        if curricula is not None:
            model.logger.record("train/curriculum_back", float(np.mean([c["back"] for c in curricula])))
        model.logger.dump(model.num_timesteps)
        self.save_checkpoint(model, venv, best=best)
        return row

    def take_best(self, model, venv) -> None:
        """keep_best: save the last policy as last_model.zip, then load the best epoch's weights
        and normaliser statistics into model and venv for the final test."""
        norm = vec_normalize(venv)
        model.save(self.out / "last_model.zip")
        if norm is not None:
            norm.save(str(self.out / "last_vecnormalize.pkl"))
        model.set_parameters(str(self.ckpt / BEST_MODEL), exact_match=True, device=model.device)
        if norm is not None:
            with open(self.ckpt / BEST_NORM, "rb") as f:
                saved = pickle.load(f)
            norm.obs_rms, norm.ret_rms = saved.obs_rms, saved.ret_rms

    def finish(self, model, venv, extra: Optional[dict] = None):
        if self.cfg.keep_best and (self.ckpt / BEST_MODEL).is_file():
            self.take_best(model, venv)
        model.save(self.out / "final_model.zip")
        norm = vec_normalize(venv)
        if norm is not None:
            norm.save(str(self.out / "final_vecnormalize.pkl"))
        predict = self.eval_predict(model, venv)
        cfg = self.cfg
        volumes = [cfg.eval_volume] + ([cfg.volume] if cfg.volume != cfg.eval_volume else [])
        final, all_rows = {}, []
        for vol in volumes:
            rows = evaluate(predict, lambda: self.make_one(vol), cfg.final_eval_episodes, seed_base=2 * EVAL_SEED_BASE)
            final[vol] = summarise(rows)
            all_rows += [dict(volume=vol, **r) for r in rows]
        atomic_write_csv(self.out / "final_eval.csv", all_rows)
        # keep SUMMARY_FIELDS in step with these keys
        summary = dict(env_id=cfg.env_id, algo=cfg.algo, label=cfg.label, config_file=cfg.config_file, seed=cfg.seed,
                       randomization=cfg.randomization, volume=cfg.volume, eval_volume=cfg.eval_volume,
                       reward_mode=cfg.reward_mode, obs_mode=cfg.obs_mode, demos=cfg.demos, env_steps=int(model.num_timesteps),
                       epochs=self.progress.epoch, train_episodes=self.progress.train_episodes,
                       wall_time_s=round(self.wall_time(), 1), final=final, test=final[cfg.eval_volume],
                       rlman_ms_version=rlman_ms.__version__, **self.progress.extra, **(extra or {}))
        curricula = curriculum_states(venv)
        if curricula is not None:
            summary["curriculum"] = curricula
        if cfg.volume != cfg.eval_volume:
            summary["generalisation_gap"] = final[cfg.volume]["success_at_end"] - final[cfg.eval_volume]["success_at_end"]
        atomic_write_json(self.out / "summary.json", summary, default=str)
        shutil.rmtree(self.ckpt, ignore_errors=True)  # the run is complete: final_model.zip replaces it
        return summary


def curriculum_states(venv) -> Optional[list]:
    """The training envs' start curricula (rlman_ms.learning.ReverseCurriculumResets), one per
    env, or None where they have none."""
    if not venv.has_attr("curriculum_state"):
        return None
    return venv.env_method("curriculum_state")


def restore_curricula(venv, curricula: list) -> None:
    """Give each training env its saved start curriculum back (--resume, --continue-from)."""
    for i, state in enumerate(curricula):
        venv.env_method("load_curriculum_state", state, indices=[i])
    print(f"curriculum restored: starts {[c['back'] for c in curricula]} steps before the demos' ends")


def vec_normalize(venv):
    v = venv
    while v is not None:
        if isinstance(v, VecNormalize):
            return v
        v = getattr(v, "venv", None)
    return None


def epoch_callback(run: Run, venv, total_steps: int):
    """SB3 callback: counts finished training episodes, runs an epoch's evaluation and
    checkpoint every epoch_episodes of them, and shows a progress bar."""

    class EpochCallback(BaseCallback):
        def _on_training_start(self):
            self.bar = tqdm(total=total_steps, initial=self.model.num_timesteps, unit="step", disable=not run.progress_bar,
                            desc=f"{run.cfg.label} {run.cfg.env_id} seed {run.cfg.seed}", dynamic_ncols=True)
            self.next_epoch = self._next()

        def _next(self):
            # episodes of parallel envs can end together: an epoch is at least epoch_episodes
            e = run.cfg.epoch_episodes
            return (run.progress.train_episodes // e + 1) * e

        def _on_step(self) -> bool:
            dones = self.locals.get("dones")
            self.bar.update(self.model.num_timesteps - self.bar.n)
            if dones is not None:
                run.progress.train_episodes += int(np.sum(dones))
            if run.progress.train_episodes >= self.next_epoch:
                row = run.end_epoch(self.model, venv)
                self.bar.set_postfix(epoch=row["epoch"], success=f"{row['success_at_end']:.2f}")
                self.next_epoch = self._next()
            return True

        def _on_training_end(self):
            self.bar.close()

    return EpochCallback()


def train(run: Run, build_model: Callable, *, normalize: bool = True, after_build: Optional[Callable] = None,
          learning_starts: Optional[int] = None) -> dict:
    """The whole run: fresh, resumed or continued, learn to total_steps, final evaluation,
    summary. build_model(venv) makes a fresh model; run.algo.load(path, venv, cfg) a saved one."""
    cfg = run.cfg
    state = run.prepare()
    if state == "finished":
        print(f"{run.out}: finished already (summary.json)")
        return json.loads((run.out / "summary.json").read_text())
    src = run.continue_from if state is None else None
    if state is None:
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        if src is not None:
            run.take_over(src)
    else:
        run.load_progress()
    # a resumed run's training envs start from new seeds: the episode in flight is not restored
    venv = run.make_venv(seed=cfg.seed * 10_007 + 101 * run.progress.epoch)
    if normalize:
        if state == "resume" and (run.ckpt / "vecnormalize.pkl").is_file():
            venv = VecNormalize.load(str(run.ckpt / "vecnormalize.pkl"), venv)
        elif src is not None and (src / "final_vecnormalize.pkl").is_file():
            venv = VecNormalize.load(str(src / "final_vecnormalize.pkl"), venv)
        else:
            # goal points are scaled by the policy's GoalFeatures instead (baselines.features)
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0,
                                norm_obs_keys=["observation"] if run.kind == "goal" else None)
    if state == "resume":
        model = run.algo.load(run.ckpt / "model.zip", venv, cfg)
        # the saved model holds the TensorBoard folder it was made with: a run folder that was moved
        # or copied before --resume must log into its own tb/, not recreate the old path
        model.tensorboard_log = str(run.out / "tb")
        if run.off_policy and (run.ckpt / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(run.ckpt / "replay_buffer.pkl")
        if (run.ckpt / "curriculum.json").is_file():
            restore_curricula(venv, json.loads((run.ckpt / "curriculum.json").read_text()))
        print(f"resumed {run.out} at epoch {run.progress.epoch}, {model.num_timesteps} env steps")
    elif src is not None:
        model = run.algo.load(src / "final_model.zip", venv, cfg)
        model.tensorboard_log = str(run.out / "tb")
        if run.off_policy:
            # the replay buffer was not kept with the finished run: fill a new one before the updates go on.
            # From learning_starts, not the saved value: a continued run's model holds its own shifted one.
            model.learning_starts = model.num_timesteps + (learning_starts or 0)
        curricula = json.loads((src / "summary.json").read_text()).get("curriculum")
        if curricula is not None:
            restore_curricula(venv, curricula)
        print(f"continuing {src} at epoch {run.progress.epoch}, {model.num_timesteps} env steps, in {run.out}")
    else:
        model = build_model(venv)
    if after_build is not None:
        after_build(model, venv)
    remaining = cfg.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=epoch_callback(run, venv, cfg.total_steps),
                    reset_num_timesteps=False, tb_log_name="run", log_interval=10)
    summary = run.finish(model, venv)
    venv.close()
    print(json.dumps(dict(env_id=summary["env_id"], label=summary["label"], seed=summary["seed"], env_steps=summary["env_steps"],
                          wall_time_s=summary["wall_time_s"], test=summary["test"])))
    return summary


def load_run(run_dir, last: bool = False) -> tuple:
    """(config, model, observation normaliser or None) of a run folder: its final model, or its
    latest checkpoint if it has not finished; last: a keep_best run's last policy instead."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise RunError(f"{run_dir} is not a run folder (no config.yaml)")
    cfg = SimpleNamespace(**cfgmod.read_saved(run_dir / "config.yaml"))
    if last:
        candidates = [(run_dir / "last_model.zip", run_dir / "last_vecnormalize.pkl")]
        missing = "no last_model.zip (only a finished keep_best run has one)"
    else:
        candidates = [(run_dir / "final_model.zip", run_dir / "final_vecnormalize.pkl"),
                      (run_dir / "checkpoint" / "model.zip", run_dir / "checkpoint" / "vecnormalize.pkl")]
        missing = "no model (final_model.zip or checkpoint/model.zip)"
    for model_path, norm_path in candidates:
        if model_path.is_file():
            break
    else:
        raise RunError(f"{run_dir} holds {missing}")
    probe = Run(cfg, out=run_dir)
    venv = DummyVecEnv([probe.make_one])  # HER models load only with an env
    norm = None
    if norm_path.is_file():
        venv = norm = VecNormalize.load(str(norm_path), venv)
        norm.training = False
    model = probe.algo.load(model_path, venv, cfg)
    return cfg, model, norm
