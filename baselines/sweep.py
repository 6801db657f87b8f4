"""Run a grid of baseline runs: tasks x algorithms x seeds x presets x volumes.

    python baselines/sweep.py --env-ids RlmanReachRail-v1 --algos ddpg_her ppo sac --seeds 0 1 2 \\
        --total-steps 50000 --jobs 2
    python baselines/sweep.py --env-ids RlmanPickPlaceRail-v1 --algos ddpg_her_demos \\
        --presets E1 E2 E3 E4 E5 E6 --volumes train --eval-volume test --seeds 0 1
    python baselines/sweep.py ... --ray auto          # the same runs as Ray tasks on a cluster

Each run lands in <root>/<env>/<algo>/<preset>-<volume>/seed<k>. A finished run (summary.json)
is skipped; an unfinished one resumes from its checkpoint. Locally the runs go through a process
pool of --jobs workers; with --ray ADDRESS ("local" starts a local Ray instance, "auto" joins a
running one) each run is a Ray task with one CPU. ddpg_her_demos / td3_her_demos take the task's shipped
demonstrations (demos/<env>/scripted/trajectory.h5) when they train with the task's default
randomisation on the full volume; any other preset or volume gets demos of its own, generated once
by the scripted expert with that preset on that training volume (<root>/_demos/<env>/<preset>-<volume>/),
so no demo (or demo-state reset) ever shows a run the held-out test volume. Anything after `--` goes
to every run.
"""
from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

from common import ALGOS  # noqa: E402


def run_dir(root: Path, env_id: str, algo: str, preset: str, volume: str, seed: int, tag=None) -> Path:
    return root / env_id / (algo + (f"+{tag}" if tag else "")) / f"{preset}-{volume}" / f"seed{seed}"


def demo_file(root: Path, env_id: str, preset: str, volume: str) -> Path:
    """The demonstrations a run with this preset and training volume learns from."""
    if preset == "default" and volume == "full":
        return REPO / "demos" / env_id / "scripted" / "trajectory.h5"
    return root / "_demos" / env_id / f"{preset}-{volume}" / "trajectory.h5"


def ensure_demos(path: Path, env_id: str, preset: str, volume: str, episodes: int = 50):
    """Generate a matched demo set with the scripted expert if it is not there yet."""
    if path.is_file() and path.with_suffix(".json").is_file():
        return
    cmd = [sys.executable, "-m", "rlman_ms.demos.generate", "--env-id", env_id, "--num-episodes", str(episodes),
           "--volume", volume, "--out", str(path.parent)]
    if preset != "default":
        cmd += ["--randomization", preset]
    print(f"generating {episodes} demos for {env_id} {preset}-{volume} -> {path.parent}")
    done = subprocess.run(cmd, cwd=str(REPO), capture_output=True, text=True)
    if not path.is_file():
        raise SystemExit(f"demo generation for {env_id} {preset}-{volume} failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")


def command(env_id, algo, preset, volume, seed, out: Path, opts) -> list[str]:
    script = ALGOS[algo][0]
    cmd = [sys.executable, str(HERE / script), "--env-id", env_id, "--seed", str(seed), "--volume", volume,
           "--out", str(out), "--resume", "--no-progress"]
    if preset != "default":
        cmd += ["--randomization", preset]
    if opts.eval_volume:
        cmd += ["--eval-volume", opts.eval_volume]
    if opts.total_steps:
        cmd += ["--total-steps", str(opts.total_steps)]
    if algo.endswith("_her_demos"):
        cmd += ["--demos", str(demo_file(Path(opts.root), env_id, preset, volume))]
    if algo.startswith("td3_"):
        cmd += ["--td3"]
    if getattr(opts, "tag", None):
        cmd += ["--tag", opts.tag]
    if algo == "sac_her":
        cmd += ["--her", "--reward-mode", "sparse"]
    return cmd + list(opts.extra)


def execute(cmd: list[str], out: str) -> dict:
    """Run one training command, its output to <out>/log.txt; also the body of a Ray task."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with open(out / "log.txt", "a") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, cwd=str(REPO)).returncode
    return dict(out=str(out), rc=rc, wall_s=round(time.time() - t0, 1), finished=(out / "summary.json").is_file())


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env-ids", nargs="+", required=True)
    p.add_argument("--algos", nargs="+", required=True, choices=list(ALGOS))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    p.add_argument("--presets", nargs="+", default=["default"], help="E1..E6 or default (the task's)")
    p.add_argument("--volumes", nargs="+", default=["full"], choices=["full", "train", "test"])
    p.add_argument("--eval-volume", default=None)
    p.add_argument("--total-steps", type=int, default=None)
    p.add_argument("--root", default="results/runs")
    p.add_argument("--tag", default=None, help="label of a variant (passed to each run; its folder is <algo>+<tag>)")
    p.add_argument("--demo-episodes", type=int, default=50, help="size of a generated matched demo set (see above)")
    p.add_argument("--jobs", type=int, default=1, help="local worker processes")
    p.add_argument("--ray", default=None, metavar="ADDRESS", help="run on Ray: an address, 'auto' or 'local'")
    p.add_argument("--dry-run", action="store_true", help="list the runs and their state only")
    argv = sys.argv[1:] if argv is None else list(argv)
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    opts = p.parse_args(argv[: argv.index("--")] if "--" in argv else argv)
    opts.extra = extra
    root = Path(opts.root)

    todo, skipped, demo_sets = [], [], set()
    for env_id, algo, preset, volume, seed in itertools.product(opts.env_ids, opts.algos, opts.presets, opts.volumes, opts.seeds):
        out = run_dir(root, env_id, algo, preset, volume, seed, opts.tag)
        if (out / "summary.json").is_file():
            skipped.append(str(out))
            continue
        todo.append((command(env_id, algo, preset, volume, seed, out, opts), str(out)))
        if algo.endswith("_her_demos"):
            demo_sets.add((env_id, preset, volume))
    print(f"{len(todo)} runs to do ({sum((Path(o) / 'checkpoint').is_dir() for _, o in todo)} resume), "
          f"{len(skipped)} finished already")
    if not opts.dry_run:
        for env_id, preset, volume in sorted(demo_sets):
            ensure_demos(demo_file(root, env_id, preset, volume), env_id, preset, volume, opts.demo_episodes)
    if opts.dry_run:
        for cmd, out in todo:
            print(out, "resume" if (Path(out) / "checkpoint").is_dir() else "new")
        return []
    if opts.ray:
        import ray

        ray.init(address=None if opts.ray == "local" else opts.ray, include_dashboard=False, log_to_driver=False)
        remote = ray.remote(num_cpus=1)(execute)
        results = ray.get([remote.remote(cmd, out) for cmd, out in todo])
        ray.shutdown()
    else:
        with ThreadPoolExecutor(max_workers=max(1, opts.jobs)) as pool:
            results = list(pool.map(lambda job: execute(*job), todo))
    for r in results:
        print(json.dumps(r))
    failed = [r for r in results if not r["finished"]]
    if failed:
        print(f"{len(failed)} runs did not finish; see their log.txt", file=sys.stderr)
    return results


if __name__ == "__main__":
    res = main()
    sys.exit(1 if any(not r["finished"] for r in res) else 0)
