"""The results report: results/REPORT.md, its figures and results/results.csv, generated from the
run folders (results/runs/) and the configs (baselines/configs/). Never edit REPORT.md by hand:
the per-task text comes from baselines/notes/<task>.md, the Targets table from baselines/targets.yaml.

    python -m baselines.report                  # rewrite results/REPORT.md, the figures, results.csv
    python -m baselines.report --check          # exit 1 if REPORT.md is not what the runs give

Each config with `report: true` is one row: its runs are results/runs/<env>/<label>/<preset>-<volume>/seed<k>
for the config's seeds. Figures, one idea each: per task the test success of its rows against env
steps (the rows trained and tested on one volume); the PickPlaceRail E1-E6 train/test bars (the
paper's Fig. 5); the image reach's final error against the initial distance (the paper's Fig. 6).
"""
from __future__ import annotations

import argparse
import csv
import json
from collections import defaultdict
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from baselines import config as cfgmod  # noqa: E402
from baselines import targets  # noqa: E402
from baselines.evaluation import bootstrap_ci, iqm, iqm_text  # noqa: E402
from baselines.sweep import preset_name, run_dir  # noqa: E402
from rlman_ms.utils.files import atomic_file, atomic_write_csv, atomic_write_text  # noqa: E402

NOTES = cfgmod.REPO / "baselines" / "notes"
HEADER = ("| task | method | config | seeds | randomisation | train -> test | test success mean ± std | IQM [95 % CI] "
          "| fail rate | gap (train - test) | env steps | wall time / run | rlman_ms |")


# What a run records that does not change what it trains: the command line's settings
# (cfgmod.RUNTIME), the config's text and how it reports, and the oldest runs' args.json bookkeeping.
BOOKKEEPING = set(cfgmod.RUNTIME) | {"description", "seeds", "report", "label"} | {"out", "resume", "tag"}


class ConfigDrift(SystemExit):
    """A reported run was trained with settings its config no longer says."""


def recorded_settings(run: Path) -> dict:
    """The settings a run was trained with: config.yaml (keys added since at their defaults,
    cfgmod.read_saved), or args.json for runs older than it."""
    if (run / "config.yaml").is_file():
        return cfgmod.read_saved(run / "config.yaml")
    if (run / "args.json").is_file():
        return json.loads((run / "args.json").read_text())
    return {}


def config_drift(run: Path, cfg, preset: str) -> dict:
    """{setting: (the run's value, the config's value)} for each trained-with setting that the
    config now gives differently. A setting the schema does not know is not compared. Two known
    renamings are not drift: the oldest runs recorded the label as `algo`, and a preset's runs
    learn from the sweep's demos matched to the preset."""
    want = vars(cfg)
    drift = {}
    for key, value in recorded_settings(run).items():
        if key in BOOKKEEPING or key not in want or value == want[key]:
            continue
        if key == "algo" and value == cfg.label:
            continue
        if key == "demos" and value and Path(value).parts[-4:] == ("_demos", cfg.env_id, f"{preset}-{cfg.volume}", "trajectory.h5"):
            continue
        drift[key] = (value, want[key])
    return drift


def load_rows(runs_root: Path) -> list[dict]:
    """One dict per reported config: the config, its runs' summaries and curves. A run trained with
    settings its config no longer gives is an error (ConfigDrift): the row would publish a number
    that its config does not reproduce."""
    rows, drifted = [], []
    for path in cfgmod.all_configs():
        cfg = cfgmod.load(path)
        if not cfg.report:
            continue
        preset = preset_name(cfg.randomization)
        runs = []
        for seed in cfg.seeds:
            d = run_dir(runs_root, cfg.env_id, cfg.label, preset, cfg.volume, seed)
            if not (d / "summary.json").is_file():
                continue
            drift = config_drift(d, cfg, preset)
            if drift:
                said = ", ".join(f"{k} {v[0]!r} (config: {v[1]!r})" for k, v in sorted(drift.items()))
                drifted.append(f"  {d}: trained with {said}")
            curve = []
            if (d / "metrics.csv").is_file():
                with open(d / "metrics.csv") as f:
                    curve = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
            runs.append(dict(dir=d, seed=seed, summary=json.loads((d / "summary.json").read_text()), curve=curve))
        rows.append(dict(cfg=cfg, config=cfgmod.relative(path), preset=preset, runs=runs))
    if drifted:
        raise ConfigDrift("error: runs whose configs have changed since they were trained; rerun them or restore "
                          "the configs:\n" + "\n".join(drifted))
    return rows


def stats(row: dict) -> dict:
    cfg, ss = row["cfg"], [r["summary"] for r in row["runs"]]
    if not ss:
        return dict(n=0)
    test = np.array([s["test"]["success_at_end"] for s in ss])
    out = dict(n=len(ss), mean=float(test.mean()), std=float(test.std()), iqm=iqm(test), ci=None,
               fail=float(np.mean([s["test"]["fail_once"] for s in ss])),
               gap=(float(np.mean([s["generalisation_gap"] for s in ss])) if cfg.volume != cfg.eval_volume else None),
               env_steps=int(np.mean([s["env_steps"] for s in ss])),
               wall_min=round(float(np.mean([s["wall_time_s"] for s in ss])) / 60, 1),
               version=" ".join(sorted({s.get("rlman_ms_version", "0.1.0") for s in ss})))
    if len(ss) >= 3:
        out["ci"] = bootstrap_ci(test)
    return out


def table_line(row: dict) -> str:
    cfg, s = row["cfg"], stats(row)
    seeds = f"{s['n']} of {len(cfg.seeds)}"
    head = f"| {cfg.env_id} | {cfg.label} | [{Path(row['config']).name}](../{row['config']}) | {seeds} | {row['preset']} | {cfg.volume} -> {cfg.eval_volume} |"
    if not s["n"]:
        return head + " not run | | | | | | |"
    ci = iqm_text(s["iqm"], s["ci"])
    gap = "" if s["gap"] is None else f"{s['gap']:.2f}"
    return head + f" {s['mean']:.2f} ± {s['std']:.2f} | {ci} | {s['fail']:.2f} | {gap} | {s['env_steps']} | {s['wall_min']} min | {s['version']} |"


def plot_curves(env_id: str, rows: list[dict], out: Path, draw: bool = True):
    rows = [r for r in rows if r["cfg"].volume == r["cfg"].eval_volume and any(run["curve"] for run in r["runs"])]
    path = out / f"curves_{env_id}.png"
    if not rows or not draw:
        return path if rows else None
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for row in rows:
        curves = [run["curve"] for run in row["runs"] if run["curve"]]
        n = min(len(c) for c in curves)
        steps = np.array([c["env_steps"] for c in curves[0][:n]])
        y = np.array([[r["success_at_end"] for r in c[:n]] for c in curves])
        mean, se = y.mean(0), y.std(0) / np.sqrt(len(curves))
        extra = "" if row["preset"] == "default" else f" {row['preset']}"
        line, = ax.plot(steps, mean, label=f"{row['cfg'].label}{extra} (n={len(curves)})")
        ax.fill_between(steps, np.clip(mean - se, 0, 1), np.clip(mean + se, 0, 1), color=line.get_color(), alpha=0.25)
    ax.set(title=env_id, xlabel="env steps", ylabel="test success at episode end", ylim=(-0.02, 1.02))
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    per_epoch = sorted({int(p["eval_episodes"]) for row in rows for run in row["runs"] for p in run["curve"] if "eval_episodes" in p})
    episodes = f" ({' or '.join(map(str, per_epoch))} test episodes per epoch)" if per_epoch else ""
    fig.text(0.01, 0.01, f"mean over seeds{episodes}; band: standard error", fontsize=6)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: Path) -> Path:
    """Write a figure atomically (PNG, 110 dpi) and close it."""
    with atomic_file(path) as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def plot_presets(env_id: str, rows: list[dict], out: Path, draw: bool = True):
    """The E1-E6 rows trained on train and tested on both volumes (the paper's Fig. 5)."""
    split = [r for r in rows if r["cfg"].volume == "train" and r["cfg"].eval_volume == "test" and r["runs"]]
    path = out / "ppr_presets.png"
    if env_id != "RlmanPickPlaceRail-v1" or not split or not draw:
        return path if env_id == "RlmanPickPlaceRail-v1" and split else None
    split.sort(key=lambda r: r["preset"])
    fig, ax = plt.subplots(figsize=(max(6.4, 0.72 * len(split) + 1.0), 3.6))
    x = np.arange(len(split))
    for i, vol in enumerate(("train", "test")):
        vals = [[run["summary"]["final"][vol]["success_at_end"] for run in r["runs"]] for r in split]
        ax.bar(x + (i - 0.5) * 0.38, [np.mean(v) for v in vals], 0.38, yerr=[np.std(v) for v in vals], capsize=3,
               label=f"tested on {vol}")
    def tick(r):  # one preset may have several rows: the budget and the training reward radius tell them apart
        radius = getattr(r["cfg"], "reward_threshold", None)
        return (f"{r['preset']}\n{stats(r)['env_steps'] // 1000}k, n={len(r['runs'])}"
                + (f"\nr = {radius * 1000:g} mm" if radius else ""))
    ax.set_xticks(x, [tick(r) for r in split], fontsize=7)
    ax.set(ylabel="success at episode end", ylim=(0, 1.05), title=f"{split[0]['cfg'].env_id}: trained on train, tested on train / test")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    fig.text(0.01, 0.01, "mean and std over seeds; r: the training reward radius (otherwise the task's)", fontsize=6)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    return _save(fig, path)


def plot_image_reach(env_id: str, rows: list[dict], out: Path, draw: bool = True):
    """Each final test episode of the image reach rows: final error against initial distance."""
    image = [r for r in rows if r["cfg"].obs_mode == "image" and r["runs"]]
    path = out / "image_reach.png"
    if not image or not draw:
        return path if image else None
    fig, ax = plt.subplots(figsize=(5.6, 3.8))
    for row in image:
        pts = []
        for run in row["runs"]:
            with open(run["dir"] / "final_eval.csv") as f:
                pts += [(float(e["initial_distance"]), float(e["final_distance"])) for e in csv.DictReader(f)]
        p = np.array(pts) * 1000
        ax.scatter(p[:, 0], p[:, 1], s=8, alpha=0.5, label=f"{row['cfg'].label} ({len(row['runs'])} runs, {len(p)} episodes)")
    ax.axhline(3.0, color="k", ls="--", lw=0.8, label="success threshold (3 mm)")
    ax.set(xlabel="initial distance (mm)", ylabel="final error (mm)", yscale="log", title="Image-based reach: final error vs initial distance")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def report_text(rows: list[dict], figures: dict) -> str:
    by_task = defaultdict(list)
    for row in rows:
        by_task[row["cfg"].env_id].append(row)
    lines = ["# Results", "",
             "Generated by `python -m baselines.report` from `results/runs/` and `baselines/configs/`: do not edit.",
             "Each row is one config (its file is linked) run at its seeds; test success is the share of 100 final",
             "test episodes (50 for the E1-E6 split) whose goal holds at the last step, averaged over seeds, with the",
             "interquartile mean and its 95 % bootstrap interval over seeds. Wall time per run on 2 CPU cores",
             "(two runs sharing them). Reproduce a row: `python -m baselines.sweep --configs <its config>`. The last",
             "column is the pack version of its runs: 0.1.0 runs predate 0.2.0's grasp servo, joint inertias and",
             "rail start poses (docs/reliability.md), so they are the earlier physics.", "",
             HEADER, "|" + "---|" * 13]
    lines += [table_line(r) for task in sorted(by_task) for r in by_task[task]]
    lines += ["", "## Targets", "",
              "What the benchmark asks of learned policies ([targets.yaml](../baselines/targets.yaml)), each judged on the",
              "best row above (highest IQM, then highest mean) that it covers with at least its seeds within its budget",
              "(`baselines.targets`).", "",
              *targets.table(rows, stats)]
    for task in sorted(by_task):
        lines += ["", f"## {task}", ""]
        note = NOTES / f"{task}.md"
        if note.is_file():
            lines += [note.read_text().strip(), ""]
        for fig in figures.get(task, []):
            lines.append(f"![{fig.stem}]({fig.name})")
    return "\n".join(lines).rstrip() + "\n"


def build(runs_root: Path, out: Path, draw: bool = True) -> str:
    """The report's text; with draw, also its figures and results.csv."""
    rows = load_rows(runs_root)
    figures = defaultdict(list)
    for task in sorted({r["cfg"].env_id for r in rows}):
        task_rows = [r for r in rows if r["cfg"].env_id == task]
        for plot in (plot_curves, plot_presets, plot_image_reach):
            path = plot(task, task_rows, out, draw)
            if path is not None:
                figures[task].append(path)
    if draw:
        _write_csv(rows, out / "results.csv")
    return report_text(rows, figures)


def _write_csv(rows, path):
    fields = ["env_id", "label", "config", "randomization", "train_volume", "test_volume", "seeds_run", "seeds",
              "success_mean", "success_std", "success_iqm", "ci_low", "ci_high", "fail_rate", "generalisation_gap",
              "env_steps", "wall_time_min"]
    out = []
    for r in rows:
        s, cfg = stats(r), r["cfg"]
        out.append(dict(env_id=cfg.env_id, label=cfg.label, config=r["config"], randomization=r["preset"], train_volume=cfg.volume,
                        test_volume=cfg.eval_volume, seeds_run=s["n"], seeds=" ".join(map(str, cfg.seeds)),
                        success_mean=s.get("mean", ""), success_std=s.get("std", ""), success_iqm=s.get("iqm", ""),
                        ci_low=s["ci"][0] if s.get("ci") else "", ci_high=s["ci"][1] if s.get("ci") else "",
                        fail_rate=s.get("fail", ""), generalisation_gap="" if s.get("gap") is None else s["gap"],
                        env_steps=s.get("env_steps", ""), wall_time_min=s.get("wall_min", "")))
    atomic_write_csv(path, out, fields)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.report", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", default="results/runs")
    p.add_argument("--out", default="results")
    p.add_argument("--check", action="store_true", help="compare with the committed REPORT.md instead of writing")
    a = p.parse_args(argv)
    runs, out = cfgmod.repo_path(a.runs), cfgmod.repo_path(a.out)
    if not runs.is_dir():
        raise SystemExit(f"error: no run folder {runs}")
    text = build(runs, out, draw=not a.check)
    report = out / "REPORT.md"
    if a.check:
        if not report.is_file() or report.read_text() != text:
            print(f"{report} is not what `python -m baselines.report` gives from {runs}: regenerate it")
            return 1
        print(f"{report} is up to date")
        return 0
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(report, text)
    print(f"wrote {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
