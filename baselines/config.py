"""Experiment configs: one YAML file holds every setting of a run (task, algorithm, its
hyperparameters, wrappers, budget, seeds). Validated in one place: unknown keys, wrong types,
values out of range and settings that contradict each other are errors that name the key.

    algo: ddpg_her
    env_id: RlmanPickRail-v1
    label: ddpg_her_demos+reset25     # the row's name in results/REPORT.md and its run folders
    seeds: [0, 1, 2]
    total_steps: 40000
    demos: demos/RlmanPickRail-v1/scripted/trajectory.h5
    demo_reset_prob: 0.25

`extends: other.yaml` (a path relative to the file) starts from another config's settings.
Keys not given take the defaults below (COMMON) and the algorithm's (its PARAMS). On the command
line `--set key=value` overrides one key (the value is read as YAML: `--set lr=3e-4`,
`--set aux_parts=[offset,tool]`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any, Callable, Optional

import yaml

import rlman_ms
from rlman_ms.learning import FINE_SCALE
from rlman_ms.randomization import PRESETS, VARIABLES, VOLUMES
from rlman_ms.robot.psm import CONTROL_MODES

REPO = Path(__file__).resolve().parent.parent
CONFIGS = REPO / "baselines" / "configs"


@dataclass(frozen=True)
class Param:
    """One config key: its default, its type(s), a help text, and an optional check that
    returns what is wrong with a value (None when it is fine)."""
    default: Any
    types: tuple
    help: str
    choices: Optional[tuple] = None
    check: Optional[Callable[[Any], Optional[str]]] = None


def positive(v):
    return None if v > 0 else "must be > 0"


def non_negative(v):
    return None if v >= 0 else "must be >= 0"


def probability(v):
    return None if 0.0 <= v <= 1.0 else "must lie in [0, 1]"


def _randomization(v):
    if v is None or (isinstance(v, str) and (v in PRESETS or v in VARIABLES)):
        return None
    if isinstance(v, list) and all(isinstance(x, str) and x in VARIABLES for x in v):
        return None
    return f"must be a preset {sorted(PRESETS)}, a variable or a list of variables from {list(VARIABLES)}"


def _seeds(v):
    return None if v and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in v) else "must be a list of seeds >= 0"


INT, FLOAT, STR, BOOL, LIST = (int,), (int, float), (str,), (bool,), (list,)
NONE = (type(None),)

COMMON = {
    "algo": Param(None, STR, "the algorithm (baselines.registry)"),
    "env_id": Param(None, STR, "the task", choices=tuple(rlman_ms.ENV_IDS)),
    "label": Param(None, STR + NONE, "the row's name in the report and its run folders (default: algo)"),
    "description": Param("", STR, "one line on what the setting is"),
    "seeds": Param([0], LIST, "seeds of the published row (sweep runs them all)", check=_seeds),
    "total_steps": Param(50_000, INT, "env steps of training", check=positive),
    "num_envs": Param(1, INT, "training envs (processes when > 1)", check=positive),
    "obs_mode": Param("state", STR, "state, or image (the 64 x 64 grey camera frames)", choices=("state", "image")),
    "control_mode": Param(None, STR + NONE, "default: the task's", choices=CONTROL_MODES + (None,)),
    "reward_mode": Param("sparse", STR, "the env's reward", choices=("sparse", "dense", "normalized_dense")),
    "randomization": Param(None, STR + LIST + NONE, "a preset, a variable or a list of them (default: the task's)", check=_randomization),
    "volume": Param("full", STR, "training volume", choices=VOLUMES),
    "eval_volume": Param(None, STR + NONE, "test volume (default: volume)", choices=VOLUMES + (None,)),
    "grasp_mode": Param(None, STR + NONE, "attach or physical (default: the task's)", choices=("attach", "physical", None)),
    "views": Param("endoscope", STR, "RlmanReachTarget-v1's cameras (image runs)", choices=("endoscope", "two_views")),
    "demos": Param(None, STR + NONE, "demonstration trajectory .h5, relative to the repository"),
    "epoch_episodes": Param(50, INT, "training episodes per epoch", check=positive),
    "eval_episodes": Param(20, INT, "test episodes after every epoch", check=positive),
    "final_eval_episodes": Param(100, INT, "test episodes of the final evaluation", check=positive),
    "keep_best": Param(False, BOOL, "the final test and final_model.zip take the epoch whose test had the most "
                       "successes at the end (then the fewest fails; the later of equals), not the last"),
    "goal_fine_scale": Param(FINE_SCALE, FLOAT, "goal policies: metres of the fine offset features (0: none)", check=non_negative),
    "obstacle_fine_scale": Param(0.0, FLOAT, "goal policies on the obstacles: metres of the tool's and rail's "
                                 "obstacle offset features (0: none)", check=non_negative),
    "obstacle_shield": Param(0.0, FLOAT, "the obstacles task: metres of the safety layer's clearance, every env's actions "
                             "keep the tool and a rail it holds or pushes that far from the obstacles (0: none)", check=non_negative),
    "obstacle_shield_climb": Param(False, BOOL, "the safety layer (obstacle_shield > 0) turns the horizontal motion it "
                                   "takes away into a rise: a push against an obstacle's side lifts over it"),
    "continue_from_label": Param(None, STR + NONE, "a stage: train on from the finished run of this label (same seed and setting)"),
    "report": Param(True, BOOL, "a row of results/REPORT.md (false for the earlier stages of a staged run)"),
}
RUNTIME = ("seed", "config_file", "threads", "no_progress")
"""Set by the command line, not by the file."""
FREE_KEYS = {"total_steps", "label", "description", "seeds", "final_eval_episodes", "config_file", "threads", "no_progress", "seed",
             "continue_from_label", "report"}
"""Keys a resumed or continued run may change: how long it trains, its label, how it reports."""


class ConfigError(ValueError):
    """A config that cannot be run: the message names the file, the key and the problem."""


def read(path) -> dict:
    """The settings of a config file, `extends` resolved (a chain of files, the nearest wins)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: a config is a mapping of keys to values")
    parent = data.pop("extends", None)
    if parent is None:
        return data
    return {**read((path.parent / parent).resolve()), **data}


def parse_set(items) -> dict:
    """--set key=value items as a dict (values read as YAML)."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set takes key=value, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def schema(algo: str) -> dict:
    from baselines import registry

    return {**COMMON, **registry.get(algo).PARAMS}


def resolve(settings: dict, where: str = "config") -> SimpleNamespace:
    """Defaults filled in and every key checked; returns the run's settings as attributes."""
    from baselines import registry

    algo = settings.get("algo")
    if algo not in registry.ALGORITHMS:
        raise ConfigError(f"{where}: algo must be one of {sorted(registry.ALGORITHMS)}, got {algo!r}")
    if not settings.get("env_id"):
        raise ConfigError(f"{where}: env_id is required (one of {list(rlman_ms.ENV_IDS)})")
    spec = schema(algo)
    unknown = sorted(set(settings) - set(spec) - set(RUNTIME))
    if unknown:
        raise ConfigError(f"{where}: unknown keys {unknown} for algo {algo!r}; valid keys: {sorted(spec)}")
    cfg = {k: p.default for k, p in spec.items()}
    cfg.update(settings)
    errors = []
    for key, p in spec.items():
        v = cfg[key]
        ok_type = isinstance(v, p.types) and not (isinstance(v, bool) and bool not in p.types)
        if not ok_type:
            errors.append(f"{key}: {v!r} is not {' or '.join(t.__name__ for t in p.types)}")
        elif p.choices is not None and v not in p.choices:
            errors.append(f"{key}: {v!r} is not one of {list(p.choices)}")
        elif p.check is not None and v is not None and (msg := p.check(v)):
            errors.append(f"{key}: {v!r} {msg}")
    if not errors:
        cfg["label"] = cfg["label"] or algo
        cfg["eval_volume"] = cfg["eval_volume"] or cfg["volume"]
        errors += [f"{msg}" for msg in _common_checks(cfg) + registry.get(algo).check(SimpleNamespace(**cfg))]
    if errors:
        raise ConfigError(f"{where}: " + "; ".join(errors))
    cfg.setdefault("threads", 1)
    cfg.setdefault("no_progress", False)
    return SimpleNamespace(**cfg)


def _common_checks(cfg: dict) -> list[str]:
    errors = []
    if cfg["demos"] is not None and not (REPO / cfg["demos"]).is_file() and not Path(cfg["demos"]).is_file():
        errors.append(f"demos: no such file {cfg['demos']!r}")
    if cfg["views"] != "endoscope" and cfg["env_id"] != "RlmanReachTarget-v1":
        errors.append("views: only RlmanReachTarget-v1 has views")
    if cfg["obstacle_shield_climb"] and not cfg["obstacle_shield"]:
        errors.append("obstacle_shield_climb: needs obstacle_shield > 0, the safety layer it changes")
    return errors


def load(path, overrides: Optional[dict] = None, seed: Optional[int] = None) -> SimpleNamespace:
    """A config file with --set overrides, resolved; seed (default: its first seed) and the
    file's path relative to the repository recorded."""
    path = Path(path)
    settings = {**read(path), **(overrides or {})}
    cfg = resolve(settings, where=str(path))
    cfg.seed = cfg.seeds[0] if seed is None else int(seed)
    cfg.config_file = relative(path)
    return cfg


def from_settings(settings: dict, seed: Optional[int] = None) -> SimpleNamespace:
    """A config from settings alone (no file): the algorithm's defaults plus settings."""
    cfg = resolve(settings, where="command line")
    cfg.seed = cfg.seeds[0] if seed is None else int(seed)
    cfg.config_file = None
    return cfg


def relative(path) -> str:
    """A path as recorded in run folders: relative to the repository where it lies inside it."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(REPO))
    except ValueError:
        return str(path)


def repo_path(path: Optional[str]) -> Optional[Path]:
    """A recorded path (relative to the repository, or absolute) as a usable path."""
    if path is None:
        return None
    p = Path(path)
    return p if p.is_absolute() else REPO / p


def to_record(cfg: SimpleNamespace) -> dict:
    """The settings as written to a run folder's config.yaml."""
    return {k: v for k, v in vars(cfg).items() if k not in ("no_progress",)}


def write(cfg: SimpleNamespace, path) -> None:
    from rlman_ms.utils.files import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(to_record(cfg), sort_keys=False))


def read_saved(path) -> dict:
    """A run folder's config.yaml, with the keys added to the schema since the run was recorded
    at their defaults: a key is only ever added with a default that keeps the earlier behaviour,
    so an earlier run ran with it. Keys the schema does not know are kept as they are."""
    saved = yaml.safe_load(Path(path).read_text()) or {}
    try:
        keys = schema(saved.get("algo"))
    except (KeyError, ValueError):
        return saved  # an unknown algorithm: the caller's error, not this one's
    return {**{k: param.default for k, param in keys.items()}, **saved}


def differ(cfg: SimpleNamespace, saved: dict, free=()) -> str:
    """The settings of cfg that differ from a run folder's saved ones (FREE_KEYS and free left
    out), as 'key (saved, here new)' text; empty if none."""
    ours = to_record(cfg)
    skip = FREE_KEYS | set(free)
    names = sorted(k for k in set(ours) | set(saved) if k not in skip and ours.get(k) != saved.get(k))
    return ", ".join(f"{k} ({saved.get(k)!r}, here {ours.get(k)!r})" for k in names)


def all_configs() -> list[Path]:
    """Every committed config, sorted."""
    return sorted(CONFIGS.rglob("*.yaml"))


def env_kwargs(cfg, volume: Optional[str] = None) -> dict:
    """gym.make arguments of a run's envs."""
    kw = dict(reward_mode=cfg.reward_mode, volume=volume or cfg.volume)
    for key in ("control_mode", "randomization", "grasp_mode"):
        if getattr(cfg, key, None) is not None:
            kw[key] = getattr(cfg, key)
    if getattr(cfg, "views", "endoscope") != "endoscope":
        kw["views"] = cfg.views
    return kw


def default_out(cfg) -> Path:
    """runs/<env>/<label>/<preset>-<volume>/seed<k>, as sweep.py lays runs out."""
    preset = cfg.randomization if isinstance(cfg.randomization, str) else ",".join(cfg.randomization or []) or "default"
    return Path("runs") / cfg.env_id / cfg.label / f"{preset}-{cfg.volume}" / f"seed{cfg.seed}"
