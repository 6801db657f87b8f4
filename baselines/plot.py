"""Figures and the results table of a folder of runs (as sweep.py lays them out).

    python baselines/plot.py --runs results/runs --out results

Writes, as PNG: curves_<env>.png (test success_at_end over env steps per algorithm and setting:
mean line, std band, standard-error band), ppr_presets.png (PickPlaceRail E1-E6 trained on
`train`, tested on `train` and on `test`), image_reach.png (final error against initial
distance for the image-based reach runs); and results.csv / results.md: one row per setting
with the final test success (mean, std, interquartile mean with a 95 % bootstrap confidence
interval over seeds, as rliable computes it), fail rate, generalisation gap, env steps and wall
time; runs.csv: the same figures, env steps and wall time for each run.
"""
from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def iqm(x) -> float:
    """Interquartile mean: the mean of the middle 50 % (scipy's trim_mean(x, 0.25), as rliable)."""
    from scipy.stats import trim_mean

    return float(trim_mean(np.asarray(x, dtype=float), 0.25))


def bootstrap_ci(x, stat=iqm, reps: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of stat over runs (resampled with replacement)."""
    x = np.asarray(x, dtype=float)
    rng = np.random.default_rng(seed)
    samples = [stat(x[rng.integers(0, len(x), len(x))]) for _ in range(reps)]
    lo, hi = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def load_runs(root: Path) -> list[dict]:
    runs = []
    for args_path in sorted(root.rglob("args.json")):
        d = args_path.parent
        args = json.loads(args_path.read_text())
        curve = []
        if (d / "metrics.csv").is_file():
            with open(d / "metrics.csv") as f:
                curve = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
        summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else None
        preset = args.get("randomization") or "default"
        if isinstance(preset, list):
            preset = ",".join(preset)
        runs.append(dict(dir=d, rel=str(d.relative_to(root)), args=args, curve=curve, summary=summary,
                         key=(args["env_id"], args["algo"], preset, args["volume"], args["eval_volume"])))
    return runs


def plot_curves(runs: list[dict], out: Path) -> list[Path]:
    by_env = defaultdict(lambda: defaultdict(list))
    for r in runs:
        if r["curve"]:
            by_env[r["key"][0]][r["key"][1:]].append(r["curve"])
    paths = []
    for env_id, groups in by_env.items():
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        for (algo, preset, vol, eval_vol), curves in sorted(groups.items()):
            n = min(len(c) for c in curves)
            steps = np.array([c["env_steps"] for c in curves[0][:n]])
            y = np.array([[row["success_at_end"] for row in c[:n]] for c in curves])
            mean, std = y.mean(0), y.std(0)
            se = std / np.sqrt(len(curves))
            label = f"{algo} {preset} {vol}->{eval_vol} (n={len(curves)})"
            line, = ax.plot(steps, mean, label=label)
            ax.fill_between(steps, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1), color=line.get_color(), alpha=0.12)
            ax.fill_between(steps, np.clip(mean - se, 0, 1), np.clip(mean + se, 0, 1), color=line.get_color(), alpha=0.3)
        ax.set(title=env_id, xlabel="env steps", ylabel="test success (at episode end)", ylim=(-0.02, 1.02))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
        fig.text(0.01, 0.01, "line: mean over seeds; dark band: standard error; light band: std", fontsize=6)
        fig.tight_layout()
        path = out / f"curves_{env_id}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def plot_presets(runs: list[dict], out: Path, env_id: str = "RlmanPickPlaceRail-v1"):
    """E1-E6 runs trained on `train` and tested on both volumes: one panel of bar pairs per
    algorithm variant (runs of different variants are never pooled)."""
    groups = defaultdict(lambda: defaultdict(lambda: dict(train=[], test=[])))
    for r in runs:
        s, a = r["summary"], r["args"]
        if s is None or a["env_id"] != env_id or a["volume"] != "train" or a["eval_volume"] != "test":
            continue
        preset = a.get("randomization") or "default"
        if isinstance(preset, str) and preset.startswith("E"):
            g = groups[a["algo"]][preset]
            g["train"].append(s["final"]["train"]["success_at_end"])
            g["test"].append(s["final"]["test"]["success_at_end"])
    if not groups:
        return None
    algos = sorted(groups)
    fig, axes = plt.subplots(len(algos), 1, figsize=(6.4, 2.9 * len(algos)), squeeze=False)
    for ax, algo in zip(axes[:, 0], algos):
        presets = sorted(groups[algo])
        x = np.arange(len(presets))
        steps = sorted({r["summary"]["env_steps"] for r in runs if r["summary"] and r["args"]["algo"] == algo
                        and r["args"]["env_id"] == env_id and r["args"]["volume"] == "train"})
        for i, vol in enumerate(("train", "test")):
            vals = [np.mean(groups[algo][p][vol]) for p in presets]
            errs = [np.std(groups[algo][p][vol]) for p in presets]
            ax.bar(x + (i - 0.5) * 0.38, vals, 0.38, yerr=errs, capsize=3, label=f"tested on {vol}")
        ax.set_xticks(x, [f"{p} (n={len(groups[algo][p]['test'])})" for p in presets])
        ax.set(title=f"{algo}, {'/'.join(f'{n // 1000}k' for n in steps)} env steps", ylabel="success at episode end", ylim=(0, 1.05))
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].legend(loc="lower left")
    fig.suptitle(f"{env_id}: trained on train, tested on train / test")
    fig.tight_layout()
    path = out / "ppr_presets.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_image_reach(runs: list[dict], out: Path):
    """One panel per image-reach variant (best final test success first): each test episode's
    final error against its initial distance, with the success threshold."""
    pts, success = defaultdict(list), defaultdict(list)
    for r in runs:
        if r["summary"] is None or r["args"]["obs_mode"] != "image" or not (r["dir"] / "final_eval.csv").is_file():
            continue
        algo = r["args"]["algo"]
        success[algo].append(r["summary"]["test"]["success_at_end"])
        with open(r["dir"] / "final_eval.csv") as f:
            for row in csv.DictReader(f):
                pts[algo].append((float(row["initial_distance"]), float(row["final_distance"])))
    if not pts:
        return None
    algos = sorted(pts, key=lambda a: -np.mean(success[a]))
    cols = min(3, len(algos))
    rows = -(-len(algos) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), sharex=True, sharey=True, squeeze=False)
    for ax, algo in zip(axes.flat, algos):
        p = np.array(pts[algo]) * 1000
        ax.scatter(p[:, 0], p[:, 1], s=8, alpha=0.5)
        ax.axhline(3.0, color="k", ls="--", lw=0.8)
        ax.set_title(f"{algo}\n{len(success[algo])} runs, {len(p)} episodes, success {np.mean(success[algo]):.2f}", fontsize=8)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    for ax in axes.flat[len(algos):]:
        ax.axis("off")
    for ax in axes[-1]:
        ax.set_xlabel("initial distance (mm)")
    for ax in axes[:, 0]:
        ax.set_ylabel("final error (mm)")
    fig.suptitle("Image-based reach: final error vs initial distance (dashed: the 3 mm success threshold)", fontsize=10)
    fig.tight_layout()
    path = out / "image_reach.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def results_table(runs: list[dict], out: Path) -> list[dict]:
    groups = defaultdict(list)
    for r in runs:
        if r["summary"] is not None:
            groups[r["key"]].append(r["summary"])
    rows = []
    for (env_id, algo, preset, vol, eval_vol), ss in sorted(groups.items()):
        test = np.array([s["test"]["success_at_end"] for s in ss])
        row = dict(env_id=env_id, algo=algo, randomization=preset, train_volume=vol, test_volume=eval_vol, seeds=len(ss),
                   success_mean=test.mean(), success_std=test.std(), success_iqm=iqm(test), success_ci_low="", success_ci_high="",
                   success_once_mean=np.mean([s["test"]["success_once"] for s in ss]),
                   fail_rate=np.mean([s["test"]["fail_once"] for s in ss]),
                   generalisation_gap=(np.mean([s["generalisation_gap"] for s in ss]) if "generalisation_gap" in ss[0] else ""),
                   env_steps=int(np.mean([s["env_steps"] for s in ss])),
                   wall_time_min=round(float(np.mean([s["wall_time_s"] for s in ss])) / 60, 1))
        if len(ss) >= 3:
            row["success_ci_low"], row["success_ci_high"] = bootstrap_ci(test)
        rows.append(row)
    if not rows:
        return rows
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    fmt = lambda v: f"{v:.2f}" if isinstance(v, float) else str(v)
    lines = ["| task | algorithm | randomisation | train -> test volume | seeds | test success mean ± std | IQM [95 % CI] | fail rate | gap (train - test) | env steps | wall time / run |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ci = f"{r['success_iqm']:.2f} [{r['success_ci_low']:.2f}, {r['success_ci_high']:.2f}]" if r["success_ci_low"] != "" else f"{r['success_iqm']:.2f} (< 3 seeds)"
        lines.append(f"| {r['env_id']} | {r['algo']} | {r['randomization']} | {r['train_volume']} -> {r['test_volume']} | {r['seeds']} | "
                     f"{r['success_mean']:.2f} ± {r['success_std']:.2f} | {ci} | {r['fail_rate']:.2f} | {fmt(r['generalisation_gap'])} | "
                     f"{r['env_steps']} | {r['wall_time_min']} min |")
    (out / "results.md").write_text("\n".join(lines) + "\n")
    run_rows = []
    for r in runs:
        s = r["summary"]
        if s is None:
            continue
        env_id, algo, preset, vol, eval_vol = r["key"]
        run_rows.append(dict(env_id=env_id, algo=algo, randomization=preset, train_volume=vol, test_volume=eval_vol,
                             seed=r["args"]["seed"], env_steps=s["env_steps"], wall_time_min=round(s["wall_time_s"] / 60, 1),
                             test_success=s["test"]["success_at_end"], test_success_once=s["test"]["success_once"],
                             fail_rate=s["test"]["fail_once"], generalisation_gap=s.get("generalisation_gap", ""),
                             run=r["rel"]))
    with open(out / "runs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(run_rows[0]))
        w.writeheader()
        w.writerows(run_rows)
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", default="results/runs", help="folder searched for run folders (args.json)")
    p.add_argument("--out", default="results")
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = load_runs(Path(a.runs))
    if not runs:
        raise SystemExit(f"no runs under {a.runs}")
    made = plot_curves(runs, out)
    made += [q for q in (plot_presets(runs, out), plot_image_reach(runs, out)) if q is not None]
    rows = results_table(runs, out)
    for q in made:
        print(q)
    print(f"{len(rows)} settings in {out / 'results.md'}")
    return made, rows


if __name__ == "__main__":
    main()
