"""The benchmark's targets (baselines/targets.yaml) judged against the reported rows: the "Targets"
table of results/REPORT.md, which says for each target whether a row meets it, and if not, by how
much it misses or why no row qualifies.

A target picks the rows it judges (task, algorithm, demos, observations, preset, volumes). A row
qualifies when it has at least min_seeds finished seeds, trained within the target's budget
(env steps; wall minutes per run where the target gives them) and, for a target that only asks
for the row, for the whole budget. Of the qualifying rows the best (highest IQM of test success,
then highest mean) is judged: met when its IQM reaches `success`, its fail rate is at most max_fail and its
train - test gap at most max_gap. With no qualifying row the table names the nearest one and
what keeps it out.
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import yaml

import rlman_ms
from baselines import config as cfgmod
from baselines.evaluation import iqm_text
from rlman_ms.randomization import PRESETS, VOLUMES

TARGETS = cfgmod.REPO / "baselines" / "targets.yaml"

KEYS = {"task", "method", "algo", "demos", "obs_mode", "presets", "volume", "eval_volume", "success", "max_fail",
        "max_gap", "max_steps", "max_wall_min"}
REQUIRED = ("task", "method", "max_steps")


class TargetError(ValueError):
    """A targets file that cannot be judged: the message names the target and the key."""


def load(path: Path = TARGETS) -> tuple[int, list[dict]]:
    """(min_seeds, targets) from a targets file, each target checked, its presets expanded to one
    target each (`preset` set; default: the task's own randomisation) and its volumes given
    (default: full, eval_volume the training volume)."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as e:
        raise TargetError(f"{path}: cannot read the targets ({e})") from None
    if not isinstance(data, dict) or not isinstance(data.get("targets"), list):
        raise TargetError(f"{path}: a targets file is a mapping with a `targets` list")
    min_seeds = data.get("min_seeds", 4)
    if not isinstance(min_seeds, int) or min_seeds < 1:
        raise TargetError(f"{path}: min_seeds must be an integer >= 1, got {min_seeds!r}")
    out = []
    for i, t in enumerate(data["targets"]):
        where = f"{path}: target {i + 1}"
        if not isinstance(t, dict):
            raise TargetError(f"{where}: a target is a mapping")
        errors = [f"unknown keys {sorted(set(t) - KEYS)}"] if set(t) - KEYS else []
        errors += [f"{k} is required" for k in REQUIRED if k not in t]
        if t.get("task") not in rlman_ms.ENV_IDS:
            errors.append(f"task {t.get('task')!r} is not one of {list(rlman_ms.ENV_IDS)}")
        for keys, check in ((("success", "max_fail", "max_gap"), cfgmod.probability), (("max_steps", "max_wall_min"), cfgmod.positive)):
            for key in (k for k in keys if k in t):
                msg = check(t[key]) if isinstance(t[key], (int, float)) and not isinstance(t[key], bool) else "must be a number"
                if msg:
                    errors.append(f"{key} {t[key]!r} {msg}")
        for p in t.get("presets", []):
            if p not in PRESETS and p != "default":
                errors.append(f"preset {p!r} is not one of {sorted(PRESETS)}")
        for key in ("volume", "eval_volume"):
            if key in t and t[key] not in VOLUMES:
                errors.append(f"{key} {t[key]!r} is not one of {list(VOLUMES)}")
        if errors:
            raise TargetError(f"{where} ({t.get('task')}, {t.get('method')}): " + "; ".join(errors))
        volume = t.get("volume", "full")
        for preset in t.get("presets", ["default"]):
            out.append({**{k: v for k, v in t.items() if k != "presets"}, "preset": preset, "volume": volume,
                        "eval_volume": t.get("eval_volume", volume)})
    return min_seeds, out


def matches(target: dict, row: dict) -> bool:
    """Whether a report row is one the target judges."""
    cfg = row["cfg"]
    return (cfg.env_id == target["task"]
            and ("algo" not in target or cfg.algo in target["algo"])
            and ("demos" not in target or (cfg.demos is not None) == target["demos"])
            and cfg.obs_mode == target.get("obs_mode", cfg.obs_mode)
            and row["preset"] == target["preset"]
            and cfg.volume == target["volume"]
            and cfg.eval_volume == target["eval_volume"])


def exclusions(target: dict, s: dict, seeds_needed: int) -> list[str]:
    """What keeps a row with these statistics (report.stats) from being judged."""
    if not s["n"]:
        return ["not run"]
    why = []
    if s["n"] < seeds_needed:
        why.append(f"{s['n']} of {seeds_needed} seeds")
    if s["env_steps"] > target["max_steps"]:
        why.append(f"{s['env_steps'] // 1000}k steps > {target['max_steps'] // 1000}k")
    if "success" not in target and s["env_steps"] < 0.99 * target["max_steps"]:
        why.append(f"{s['env_steps'] // 1000}k steps of the {target['max_steps'] // 1000}k budget")
    if "max_wall_min" in target and s["wall_min"] > target["max_wall_min"]:
        why.append(f"{s['wall_min']:.0f} min a run > {target['max_wall_min']:.0f}")
    return why


def shortfalls(target: dict, s: dict) -> list[str]:
    """How a judged row misses the target (empty: it meets it)."""
    out = []
    if "success" in target and s["iqm"] < target["success"] - 1e-9:
        out.append(f"IQM {s['iqm']:.2f} < {target['success']:.2f}, missed by {target['success'] - s['iqm']:.2f}")
    if "max_fail" in target and s["fail"] > target["max_fail"] + 1e-9:
        out.append(f"fail rate {s['fail']:.2f} > {target['max_fail']:.2f}, missed by {s['fail'] - target['max_fail']:.2f}")
    if "max_gap" in target and s.get("gap") is not None and s["gap"] > target["max_gap"] + 1e-9:
        out.append(f"gap {s['gap']:.2f} > {target['max_gap']:.2f}, missed by {s['gap'] - target['max_gap']:.2f}")
    return out


def judge(target: dict, rows: list[dict], stats: Callable[[dict], dict], seeds_needed: int) -> dict:
    """The target's verdict: status (met, missed, row, no row), the row judged or the nearest one,
    its statistics, and the reasons."""
    cands = [(r, stats(r)) for r in rows if matches(target, r)]
    if not cands:
        return dict(status="no row", row=None, stats=None, why=["no reported config matches"])
    ok = [(r, s) for r, s in cands if not exclusions(target, s, seeds_needed)]
    if not ok:
        # the nearest row: the most seeds run, then the highest IQM
        r, s = max(cands, key=lambda c: (min(c[1]["n"], seeds_needed), c[1].get("iqm", -1.0)))
        return dict(status="no row", row=r, stats=s, why=exclusions(target, s, seeds_needed))
    graded = [(r, s, shortfalls(target, s)) for r, s in ok]
    # equal IQMs (4 seeds: the mean of the middle two) go to the higher mean; rounded so that
    # float noise in equal figures does not decide
    r, s, short = max(graded, key=lambda g: (not g[2], round(g[1]["iqm"], 9), round(g[1]["mean"], 9)))
    if "success" not in target:
        return dict(status="row", row=r, stats=s, why=[])
    return dict(status="missed" if short else "met", row=r, stats=s, why=short)


def _budget(target: dict) -> str:
    steps = f"<= {target['max_steps'] // 1000}k steps"
    return steps + (f", <= {target['max_wall_min'] / 60:g} h" if "max_wall_min" in target else "")


def _ask(target: dict) -> str:
    if "success" not in target:
        return "a row at the budget"
    ask = f"IQM >= {target['success']:.2f}"
    ask += f", fail <= {target['max_fail']:.2f}" if "max_fail" in target else ""
    ask += f", gap <= {target['max_gap']:.2f}" if "max_gap" in target else ""
    return ask


def table(rows: list[dict], stats: Callable[[dict], dict], path: Path = TARGETS) -> list[str]:
    """The report's Targets table, one line per target (per preset for a multi-preset target)."""
    seeds_needed, targets = load(path)
    lines = ["| task | method | setting | target | budget | judged row | seeds | IQM [95 % CI] | mean | fail | verdict |",
             "|" + "---|" * 11]
    for t in targets:
        v = judge(t, rows, stats, seeds_needed)
        setting = t["preset"] + (f", {t['volume']} -> {t['eval_volume']}" if t["volume"] != "full" else "")
        head = f"| {t['task']} | {t['method']} | {setting} | {_ask(t)} | {_budget(t)} |"
        s = v["stats"]
        if v["row"] is None or not s["n"]:
            name = "" if v["row"] is None else v["row"]["cfg"].label
            lines.append(head + f" {name} | | | | | no row: {'; '.join(v['why'])} |")
            continue
        ci = iqm_text(s["iqm"], s.get("ci"))
        verdict = {"met": "met", "row": "row",
                   "missed": "missed: " + "; ".join(v["why"]),
                   "no row": "no row at the budget: " + "; ".join(v["why"])}[v["status"]]
        lines.append(head + f" {v['row']['cfg'].label} | {s['n']} | {ci} | {s['mean']:.2f} | {s['fail']:.2f} | {verdict} |")
    return lines
