"""What the baseline scripts share: one set of flags, the envs, epoch evaluation, outputs
(TensorBoard, metrics.csv, checkpoints, summary.json) and --resume.

An epoch is `--epoch-episodes` (50) training episodes; after each, `--eval-episodes` (20) test
episodes with the deterministic policy on `--eval-volume` (fixed seeds, the same every epoch)
give one row of metrics.csv: success_at_end, success_once, fail_once, return, final_distance.
Episodes have the task's fixed length in training and testing (terminations ignored), so
success_at_end asks that the goal is still met at the last step.

Outputs in --out: args.json, metrics.csv, tb/ (TensorBoard), checkpoint/ (model, optimiser,
replay buffer, observation normaliser, RNG and counters; written after every epoch, atomically),
final_model.zip, final_eval.csv (one row per final test episode) and summary.json. --resume
continues an interrupted run from its checkpoint; a finished run (summary.json) is left alone.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import random
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Optional

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # run as a script from a checkout

import rlman_ms  # noqa: E402
from rlman_ms.learning import FINE_SCALE, GoalEnvWrapper, make_env  # noqa: E402
from rlman_ms.randomization import PRESETS, VOLUMES  # noqa: E402

EVAL_SEED_BASE = 1_000_000  # test episodes use seeds EVAL_SEED_BASE + i, disjoint from training's
CSV_FIELDS = ("epoch", "env_steps", "train_episodes", "wall_time_s", "success_at_end", "success_once", "fail_once",
              "fail_at_end", "return", "final_distance", "eval_episodes")


def build_parser(algo: str, description: str, *, total_steps: int, num_envs: int, reward_mode: str,
                 obs_modes=("state",)) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--env-id", required=True, choices=list(rlman_ms.ENV_IDS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--total-steps", type=int, default=total_steps, help="env steps of training")
    p.add_argument("--num-envs", type=int, default=num_envs, help="training envs (processes when > 1)")
    p.add_argument("--obs-mode", default=obs_modes[0], choices=list(obs_modes))
    p.add_argument("--control-mode", default=None, help="default: the task's")
    p.add_argument("--reward-mode", default=reward_mode, choices=["sparse", "dense", "normalized_dense"])
    p.add_argument("--randomization", default=None, help="E1..E6 or comma-separated variables; default: the task's")
    p.add_argument("--volume", default="full", choices=list(VOLUMES), help="training volume")
    p.add_argument("--eval-volume", default=None, choices=list(VOLUMES), help="test volume (default: --volume)")
    p.add_argument("--grasp-mode", default=None, choices=["attach", "physical"])
    p.add_argument("--demos", default=None, help="demonstration trajectory .h5 (ManiSkill format)")
    if "image" in obs_modes:
        from rlman_ms.envs.reach_target import RlmanReachTargetEnv

        p.add_argument("--views", default="endoscope", choices=list(RlmanReachTargetEnv.VIEWS),
                       help="RlmanReachTarget-v1's cameras, one grey channel each: the endoscope (the paper's frame), or "
                            "a closer endoscope and a side camera that shows depth")
        p.add_argument("--cnn", default="nature", choices=["nature", "keypoints"],
                       help="image encoder: SB3's NatureCNN, or rlman_ms.learning.KeypointFeatures (a spatial softmax per view)")
    p.add_argument("--out", default=None, help=f"output folder (default runs/<env>/{algo}/seed<seed>)")
    p.add_argument("--resume", action="store_true", help="continue from --out's checkpoint if there is one")
    p.add_argument("--continue-from", default=None, metavar="RUN_DIR",
                   help="a finished run of the same flags: train its final model (weights, optimiser, step count) on to "
                        "--total-steps in --out, after its metrics.csv rows; an off-policy run starts a new replay buffer, "
                        "filled by --learning-starts random steps as at a fresh start")
    p.add_argument("--epoch-episodes", type=int, default=50)
    p.add_argument("--eval-episodes", type=int, default=20)
    p.add_argument("--final-eval-episodes", type=int, default=100)
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--goal-fine-scale", type=float, default=FINE_SCALE,
                   help="goal policies: metres of the fine offset features tanh((desired - achieved) / s) and "
                        "tanh(tool-to-site / s); 0 leaves them out")
    p.add_argument("--tag", default=None, help="a label appended to the algorithm name (algo+tag), e.g. for a hyperparameter variant")
    return p


def finish_args(args, algo: str):
    args.algo = algo + (f"+{args.tag}" if args.tag else "")
    if args.out is None:
        args.out = f"runs/{args.env_id}/{algo}/seed{args.seed}"
    if args.eval_volume is None:
        args.eval_volume = args.volume
    if args.randomization is not None and args.randomization not in PRESETS and "," in args.randomization:
        args.randomization = [v.strip() for v in args.randomization.split(",") if v.strip()]
    if args.total_steps <= 0 or args.epoch_episodes <= 0 or args.eval_episodes <= 0:
        raise SystemExit("--total-steps, --epoch-episodes and --eval-episodes must be positive")
    if args.continue_from:
        check_continue_from(args)
    return args


# flags a resumed or continued run may change: where it writes, how long it trains, its label, how it shows progress
RUN_FREE_FLAGS = {"out", "resume", "total_steps", "tag", "algo", "no_progress", "threads", "continue_from"}


def check_continue_from(args):
    """--continue-from's run must be finished, shorter than --total-steps and trained with the same flags."""
    src = Path(args.continue_from)
    missing = [name for name in ("summary.json", "final_model.zip", "args.json", "metrics.csv") if not (src / name).is_file()]
    if missing:
        raise SystemExit(f"--continue-from {src}: not a finished run (no {', '.join(missing)})")
    if src.resolve() == Path(args.out).resolve():
        raise SystemExit("--continue-from and --out are the same folder: continue into a new --out")
    steps = json.loads((src / "summary.json").read_text())["env_steps"]
    if args.total_steps <= steps:
        raise SystemExit(f"--continue-from {src} trained {steps} env steps already: --total-steps must be more")
    differ = flags_differ(args, json.loads((src / "args.json").read_text()))
    if differ:
        raise SystemExit(f"--continue-from {src} was trained with other settings: {differ}")


def flags_differ(args, saved: dict) -> str:
    """The settings of args that differ from a run's saved args.json (those a run may change left out),
    as 'name (saved, here new)' text; empty if none. Flags newer than the saved run are not compared."""
    ours = json.loads(json.dumps(vars(args), default=str))
    names = sorted(k for k in saved if k not in RUN_FREE_FLAGS and ours.get(k) != saved[k])
    text = [f"{k} ({saved[k]!r}, here {ours.get(k)!r})" for k in names]
    if saved.get("algo", "").split("+")[0] != args.algo.split("+")[0]:
        text.insert(0, f"algorithm ({saved['algo']!r}, here {args.algo!r})")
    return ", ".join(text)


def image_policy_kwargs(args) -> dict:
    """policy_kwargs for the image encoder --cnn chose (none: SB3's NatureCNN)."""
    if getattr(args, "cnn", "nature") == "keypoints":
        from rlman_ms.learning import KeypointFeatures

        return dict(features_extractor_class=KeypointFeatures)
    return {}


def env_kwargs(args, volume: Optional[str] = None) -> dict:
    kw = dict(reward_mode=args.reward_mode, volume=volume or args.volume)
    if args.control_mode:
        kw["control_mode"] = args.control_mode
    if args.randomization is not None:
        kw["randomization"] = args.randomization
    if args.grasp_mode:
        kw["grasp_mode"] = args.grasp_mode
    if getattr(args, "views", "endoscope") != "endoscope":  # runs from before the flag have none
        kw["views"] = args.views
    return kw


def max_steps(env_id: str) -> int:
    import gymnasium as gym

    return int(gym.spec(env_id).max_episode_steps)


# --------------------------------------------------------------------------- evaluation
def _goal_points(env):
    u = env.unwrapped
    return u.achieved_goal()[0].cpu().numpy(), u.desired_goal()[0].cpu().numpy()


def evaluate(predict: Callable, make: Callable, episodes: int, seed_base: int = EVAL_SEED_BASE,
             video_dir: Optional[str] = None) -> list[dict]:
    """Run `episodes` test episodes (seeds seed_base + i) with predict(obs) -> action; make()
    builds the env. An episode runs to the step limit (success must hold at the end) unless it
    fails first: a fail (a collision, the rail off the table) ends it, unsuccessful, as the
    tasks' termination defines it. One dict per episode."""
    env = make()
    rows = []
    try:
        for i in range(episodes):
            obs, info = env.reset(seed=seed_base + i)
            a0, d0 = _goal_points(env)
            ret, success_once, fail_once, steps = 0.0, False, False, 0
            while True:
                obs, reward, term, trunc, info = env.step(predict(obs))
                ret += reward
                steps += 1
                success_once |= bool(info["success"])
                failed = bool(info.get("fail", False))
                fail_once |= failed
                if term or trunc or failed:
                    break
            a1, d1 = _goal_points(env)
            rows.append(dict(seed=seed_base + i, success_at_end=bool(info["success"]) and not fail_once, success_once=success_once,
                             fail_once=fail_once, fail_at_end=bool(info.get("fail", False)), ret=ret, steps=steps,
                             initial_distance=float(np.linalg.norm(d0 - a0)), final_distance=float(np.linalg.norm(d1 - a1))))
    finally:
        env.close()
    return rows


def summarise(rows: list[dict]) -> dict:
    m = lambda k: float(np.mean([r[k] for r in rows]))
    return dict(success_at_end=m("success_at_end"), success_once=m("success_once"), fail_once=m("fail_once"),
                fail_at_end=m("fail_at_end"), **{"return": m("ret")}, final_distance=m("final_distance"),
                eval_episodes=len(rows))


# --------------------------------------------------------------------------- the run
# summary.json's keys that every run writes (Run.finish); the others are the run's extras
SUMMARY_FIELDS = {"env_id", "algo", "seed", "randomization", "volume", "eval_volume", "reward_mode", "obs_mode", "demos",
                  "env_steps", "epochs", "train_episodes", "wall_time_s", "final", "test", "generalisation_gap"}


@dataclass
class Progress:
    """Counters saved with each checkpoint."""
    epoch: int = 0
    train_episodes: int = 0
    wall_time_s: float = 0.0
    finished_steps: int = 0
    extra: dict = field(default_factory=dict)


class Run:
    """A training run's folder, outputs and checkpoints. The algorithm script supplies
    build_model(venv) and a kind ("state", "goal", "image")."""

    def __init__(self, args, kind: str, *, off_policy: bool, make_kwargs: Optional[dict] = None,
                 wrap_env: Optional[Callable] = None, wrap_train_env: Optional[Callable] = None):
        self.args, self.kind, self.off_policy = args, kind, off_policy
        self.make_kwargs = make_kwargs or {}
        self.wrap_env = wrap_env  # every env of the run
        self.wrap_train_env = wrap_train_env  # the training envs only (e.g. demo-state resets)
        # runs made before the fine goal features existed have no goal_fine_scale: none
        self.fine_scale = getattr(args, "goal_fine_scale", None) or None
        self.out = Path(args.out)
        self.ckpt = self.out / "checkpoint"
        self.progress = Progress()
        self._t0 = time.time()
        torch.set_num_threads(max(1, args.threads))
        # subnormal floats in the weights or activations slow CPU convolutions several-fold (an
        # image DQN seed ran its updates 6x slower than its siblings); flushing them to zero
        # changes nothing a float32 network can resolve
        torch.set_flush_denormal(True)

    # ---- envs
    def make_one(self, volume: Optional[str] = None, **kw):
        # kw overrides the run's env settings (e.g. another randomization for pretraining data)
        env = make_env(self.args.env_id, self.kind, ignore_terminations=True, fine_scale=self.fine_scale,
                       **{**env_kwargs(self.args, volume), **self.make_kwargs, **kw})
        return self.wrap_env(env) if self.wrap_env else env

    def goal_policy_kwargs(self, **kwargs) -> dict:
        from rlman_ms.learning import goal_policy_kwargs

        probe = self.make_one()
        out = goal_policy_kwargs(probe, fine_scale=self.fine_scale, **kwargs)
        probe.close()
        return out

    def make_venv(self, seed: int):
        from rlman_ms.learning import make_vec_env

        def wrap(env):
            env = self.wrap_env(env) if self.wrap_env else env
            return self.wrap_train_env(env) if self.wrap_train_env else env

        return make_vec_env(self.args.env_id, self.args.num_envs, self.kind, seed=seed, wrap=wrap,
                            ignore_terminations=True, fine_scale=self.fine_scale, **env_kwargs(self.args), **self.make_kwargs)

    # ---- files
    def prepare(self) -> Optional[str]:
        """Returns 'finished', 'resume' or None (a fresh start)."""
        if (self.out / "summary.json").is_file():
            if self.args.resume:
                return "finished"
            raise SystemExit(f"{self.out} holds a finished run (summary.json); choose another --out")
        for cand in (self.ckpt, self.out / "checkpoint.old"):
            if (cand / "progress.json").is_file():
                if not self.args.resume:
                    raise SystemExit(f"{self.out} holds an unfinished run; pass --resume to continue it or choose another --out")
                if (self.out / "args.json").is_file():
                    differ = flags_differ(self.args, json.loads((self.out / "args.json").read_text()))
                    if differ:
                        raise SystemExit(f"{self.out} was started with other settings; resume it with its own: {differ}")
                if cand != self.ckpt:
                    shutil.rmtree(self.ckpt, ignore_errors=True)
                    cand.rename(self.ckpt)
                return "resume"
        if self.out.exists() and any(self.out.iterdir()) and not self.args.resume:
            raise SystemExit(f"{self.out} is not empty; choose another --out")
        self.out.mkdir(parents=True, exist_ok=True)
        (self.out / "args.json").write_text(json.dumps(vars(self.args), indent=2, default=str))
        return None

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
        extra = {k: v for k, v in summary.items() if k not in SUMMARY_FIELDS}
        extra.update(continued_from=str(src.resolve()), continued_at_steps=summary["env_steps"])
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

    def save_checkpoint(self, model, venv):
        tmp = self.out / "checkpoint.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        model.save(tmp / "model.zip")
        if self.off_policy and getattr(model, "replay_buffer", None) is not None:
            model.save_replay_buffer(tmp / "replay_buffer.pkl")
        norm = _vec_normalize(venv)
        if norm is not None:
            norm.save(str(tmp / "vecnormalize.pkl"))
        torch.save(dict(python=random.getstate(), numpy=np.random.get_state(), torch=torch.get_rng_state()), tmp / "rng.pt")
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
        norm = _vec_normalize(venv)

        def predict(obs):
            if norm is not None:
                obs = norm.normalize_obs(obs)
            action, _ = model.predict(obs, deterministic=True)
            return action
        return predict

    def _test_row(self, model, venv) -> dict:
        """An epoch test on the test volume, as a metrics.csv row for the current epoch."""
        s = summarise(evaluate(self.eval_predict(model, venv), lambda: self.make_one(self.args.eval_volume), self.args.eval_episodes))
        return dict(epoch=self.progress.epoch, env_steps=int(model.num_timesteps), train_episodes=self.progress.train_episodes,
                    wall_time_s=round(self.wall_time(), 1), **s)

    def write_start_row(self, model, venv):
        """metrics.csv's epoch-0 row: the test of the policy before its first env step (after
        pretraining); it starts the file, so a restarted fresh run does not repeat it."""
        self._write_rows([self._test_row(model, venv)], mode="w")

    def end_epoch(self, model, venv):
        self.progress.epoch += 1
        row = self._test_row(model, venv)
        self._write_rows([row])
        for k in ("success_at_end", "success_once", "fail_once", "return", "final_distance"):
            model.logger.record(f"eval/{k}", row[k])
        model.logger.record("time/epoch", self.progress.epoch)
        model.logger.dump(model.num_timesteps)
        self.save_checkpoint(model, venv)
        return row

    def finish(self, model, venv, extra: Optional[dict] = None):
        model.save(self.out / "final_model.zip")
        norm = _vec_normalize(venv)
        if norm is not None:
            norm.save(str(self.out / "final_vecnormalize.pkl"))
        predict = self.eval_predict(model, venv)
        volumes = [self.args.eval_volume] + ([self.args.volume] if self.args.volume != self.args.eval_volume else [])
        final, all_rows = {}, []
        for vol in volumes:
            rows = evaluate(predict, lambda: self.make_one(vol), self.args.final_eval_episodes, seed_base=2 * EVAL_SEED_BASE)
            final[vol] = summarise(rows)
            all_rows += [dict(volume=vol, **r) for r in rows]
        with open(self.out / "final_eval.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(all_rows[0]))
            w.writeheader()
            w.writerows(all_rows)
        # keep SUMMARY_FIELDS in step with these keys (test_continue_a_finished_run_to_more_steps checks it)
        summary = dict(env_id=self.args.env_id, algo=self.args.algo, seed=self.args.seed, randomization=self.args.randomization,
                       volume=self.args.volume, eval_volume=self.args.eval_volume, reward_mode=self.args.reward_mode,
                       obs_mode=self.args.obs_mode, demos=self.args.demos, env_steps=int(model.num_timesteps),
                       epochs=self.progress.epoch, train_episodes=self.progress.train_episodes,
                       wall_time_s=round(self.wall_time(), 1), final=final, test=final[self.args.eval_volume],
                       **self.progress.extra, **(extra or {}))
        if self.args.volume != self.args.eval_volume:
            summary["generalisation_gap"] = final[self.args.volume]["success_at_end"] - final[self.args.eval_volume]["success_at_end"]
        (self.out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
        shutil.rmtree(self.ckpt, ignore_errors=True)  # the run is complete: final_model.zip replaces it
        return summary


def _vec_normalize(venv):
    from stable_baselines3.common.vec_env import VecNormalize

    v = venv
    while v is not None:
        if isinstance(v, VecNormalize):
            return v
        v = getattr(v, "venv", None)
    return None


def epoch_callback(run: Run, venv, total_steps: int):
    """SB3 callback: counts finished training episodes, runs an epoch's evaluation and
    checkpoint every epoch_episodes of them, and shows a progress bar."""
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm import tqdm

    class EpochCallback(BaseCallback):
        def _on_training_start(self):
            self.bar = tqdm(total=total_steps, initial=self.model.num_timesteps, unit="step", disable=run.args.no_progress,
                            desc=f"{run.args.algo} {run.args.env_id} seed {run.args.seed}", dynamic_ncols=True)
            self.next_epoch = self._next()

        def _next(self):
            # episodes of parallel envs can end together: an epoch is at least epoch_episodes
            e = run.args.epoch_episodes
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


def train(run: Run, build_model: Callable, load_model: Callable, *, normalize: bool = True,
          after_build: Optional[Callable] = None) -> dict:
    """The whole run: fresh or resumed, learn to --total-steps, final evaluation, summary."""
    from stable_baselines3.common.vec_env import VecNormalize

    args = run.args
    state = run.prepare()
    if state == "finished":
        print(f"{run.out}: finished already (summary.json)")
        return json.loads((run.out / "summary.json").read_text())
    src = Path(args.continue_from) if state is None and args.continue_from else None
    if state is None:
        random.seed(args.seed)
        np.random.seed(args.seed)
        torch.manual_seed(args.seed)
        if src is not None:
            run.take_over(src)
    else:
        run.load_progress()
    # a resumed run's training envs start from new seeds: the episode in flight is not restored
    venv = run.make_venv(seed=args.seed * 10_007 + 101 * run.progress.epoch)
    if normalize:
        if state == "resume" and (run.ckpt / "vecnormalize.pkl").is_file():
            venv = VecNormalize.load(str(run.ckpt / "vecnormalize.pkl"), venv)
        elif src is not None and (src / "final_vecnormalize.pkl").is_file():
            venv = VecNormalize.load(str(src / "final_vecnormalize.pkl"), venv)
        else:
            # goal points are scaled by the policy's GoalFeatures instead (see rlman_ms.learning)
            venv = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0,
                                norm_obs_keys=["observation"] if run.kind == "goal" else None)
    if state == "resume":
        model = load_model(run.ckpt / "model.zip", venv)
        # the saved model holds the TensorBoard folder it was made with: a run folder that was moved
        # or copied before --resume must log into its own tb/, not recreate the old path
        model.tensorboard_log = str(run.out / "tb")
        if run.off_policy and (run.ckpt / "replay_buffer.pkl").is_file():
            model.load_replay_buffer(run.ckpt / "replay_buffer.pkl")
        print(f"resumed {run.out} at epoch {run.progress.epoch}, {model.num_timesteps} env steps")
    elif src is not None:
        model = load_model(src / "final_model.zip", venv)
        model.tensorboard_log = str(run.out / "tb")
        if run.off_policy:
            # the replay buffer was not kept with the finished run: fill a new one before the updates go on.
            # From --learning-starts, not the saved value: a continued run's model holds its own shifted one.
            model.learning_starts = model.num_timesteps + args.learning_starts
        print(f"continuing {src} at epoch {run.progress.epoch}, {model.num_timesteps} env steps, in {run.out}")
    else:
        model = build_model(venv)
    if after_build is not None:
        after_build(model, venv)
    remaining = args.total_steps - model.num_timesteps
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=epoch_callback(run, venv, args.total_steps),
                    reset_num_timesteps=False, tb_log_name="run", log_interval=10)
    summary = run.finish(model, venv)
    venv.close()
    print(json.dumps(dict(env_id=summary["env_id"], algo=summary["algo"], seed=summary["seed"], env_steps=summary["env_steps"],
                          wall_time_s=summary["wall_time_s"], test=summary["test"]), indent=None))
    return summary


# --------------------------------------------------------------------------- loading runs
ALGOS = {
    # name: (script, kind, SB3 class name, trains on a VecNormalize'd env)
    "ppo": ("ppo.py", "state", "PPO", True),
    "sac": ("sac.py", "state", "SAC", True),
    "sac_her": ("sac.py", "goal", "SAC", True),
    "ddpg_her": ("ddpg_her.py", "goal", "DDPGDemo", True),
    "ddpg_her_demos": ("ddpg_her.py", "goal", "DDPGDemo", True),
    "td3_her": ("ddpg_her.py", "goal", "DDPGDemo", True),
    "td3_her_demos": ("ddpg_her.py", "goal", "DDPGDemo", True),
    "dagger": ("dagger.py", "goal", "DAgger", True),  # imitation with the scripted expert as labeller
    "dqn_image": ("dqn_image.py", "image", "DQNDemo", False),  # SB3's DQN unless given demos
    "ppo_image": ("ppo_image.py", "image", "PPO", False),  # ppo.py --obs-mode image
}


def algo_class(name: str):
    import stable_baselines3 as sb3

    if name == "DDPGDemo":
        from ddpg_her import DDPGDemo
        return DDPGDemo
    if name == "DAgger":
        from dagger import DAgger
        return DAgger
    if name == "DQNDemo":
        from dqn_image import DQNDemo
        return DQNDemo
    return getattr(sb3, name)


def load_run(run_dir) -> tuple:
    """(args namespace, model, observation normaliser or None) of a run folder: its final model,
    or its latest checkpoint if it has not finished."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    run_dir = Path(run_dir)
    if not (run_dir / "args.json").is_file():
        raise SystemExit(f"{run_dir} is not a run folder (no args.json)")
    args = argparse.Namespace(**json.loads((run_dir / "args.json").read_text()))
    base = args.algo.split("+")[0]
    if base not in ALGOS:
        raise SystemExit(f"{run_dir}: unknown algorithm {args.algo!r}")
    _, kind, cls, normalized = ALGOS[base]
    if getattr(args, "obs_mode", None) == "image":  # e.g. dagger.py --obs-mode image
        kind, normalized = "image", False
    for model_path, norm_path in ((run_dir / "final_model.zip", run_dir / "final_vecnormalize.pkl"),
                                  (run_dir / "checkpoint" / "model.zip", run_dir / "checkpoint" / "vecnormalize.pkl")):
        if model_path.is_file():
            break
    else:
        raise SystemExit(f"{run_dir} holds no model (final_model.zip or checkpoint/model.zip)")
    probe = Run(args, kind, off_policy=False, wrap_env=_wrapper_for(base, args))
    venv = DummyVecEnv([probe.make_one])  # HER models load only with an env
    norm = None
    if normalized and norm_path.is_file():
        venv = norm = VecNormalize.load(str(norm_path), venv)
        norm.training = False
    model = algo_class(cls).load(model_path, env=venv, device="cpu")
    return args, model, norm


def _wrapper_for(algo: str, args=None):
    if algo == "dqn_image":
        from rlman_ms.learning import DiscreteStepActions
        fraction = getattr(args, "step_fraction", 0.5)
        return lambda env: DiscreteStepActions(env, fraction)
    return None
