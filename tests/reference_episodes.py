"""Reference episodes: 3 scripted-expert episodes per task (default options, seeds 0-2), their
observations, rewards (dense) and infos at every step. The test compares a fresh recording with
the stored one, so a change that is meant to leave episodes alone (a faster step path) is checked
to do so. Rewrite the file only when episodes are meant to change:

    python tests/reference_episodes.py --write

The CPU simulation is deterministic on one machine but not bit-identical across CPU families: on an
AVX-512 Xeon (with AMX) the contact-rich episodes (the kidney, the obstacles) part from those
recorded on the first CI machine (by up to 0.02 in the state vector), with the same packages and
whatever torch's CPU dispatch (docs/reliability.md, Determinism). So a machine of another family
stores its own recording beside the first (``--add NAME``: data/reference_episodes_NAME.npz) and
the test accepts a fresh recording that matches any stored one; a code change that alters
episodes matches none. ``--write`` rewrites the first and deletes the others, which then have to
be recorded again on their machines.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import rlman_ms
from rlman_ms.experts import make_expert

PATH = Path(__file__).parent / "data" / "reference_episodes.npz"
SEEDS = (0, 1, 2)


def stored_paths() -> list[Path]:
    """The first recording, then those of other CPU families (see the module doc)."""
    # not a half-written .tmp.npz that a killed --add left behind
    return [PATH] + sorted(p for p in PATH.parent.glob(PATH.stem + "_*.npz") if not p.name.endswith(".tmp.npz"))


def record(env_id: str, seeds=SEEDS) -> dict[str, np.ndarray]:
    """{"<seed>/obs": (T + 1, D), "<seed>/reward": (T,), "<seed>/info/<key>": (T, ...)}."""
    env = gym.make(env_id, obs_mode="state", reward_mode="dense", render_backend="none")
    expert = make_expert(env_id)
    steps = gym.spec(env_id).max_episode_steps
    out = {}
    for seed in seeds:
        obs, _ = env.reset(seed=seed)
        observations, rewards, infos = [obs[0].clone()], [], {}
        for _ in range(steps):
            obs, reward, term, trunc, info = env.step(expert(env))
            observations.append(obs[0].clone())
            rewards.append(reward[0].clone())
            for key, value in info.items():
                if isinstance(value, torch.Tensor):
                    infos.setdefault(key, []).append(value[0].clone().float())
            if bool(term[0]) or bool(trunc[0]):
                break
        out[f"{seed}/obs"] = torch.stack(observations).numpy()
        out[f"{seed}/reward"] = torch.stack(rewards).float().numpy()
        for key, values in infos.items():
            out[f"{seed}/info/{key}"] = torch.stack(values).numpy()
    env.close()
    return out


def record_all() -> dict[str, np.ndarray]:
    return {f"{env_id}/{key}": value for env_id in rlman_ms.ENV_IDS for key, value in record(env_id).items()}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--write", action="store_true", help=f"(re)write {PATH} and delete the other CPU families' recordings")
    parser.add_argument("--add", metavar="NAME", help="store this machine's recording beside the first, for another CPU family")
    args = parser.parse_args(argv)
    if args.write == bool(args.add):
        parser.error("pass --write (episodes are meant to change) or --add NAME (another CPU family)")
    if args.add and not args.add.replace("-", "").isalnum():
        parser.error(f"--add {args.add!r}: use letters, digits and '-'")
    target = PATH if args.write else PATH.with_name(f"{PATH.stem}_{args.add}.npz")
    data = record_all()
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **data)
    tmp.replace(target)
    if args.write:
        for other in stored_paths()[1:]:
            other.unlink()
            print(f"deleted {other}: record it again on its machine (--add)")
    print(f"wrote {target} ({target.stat().st_size / 1e3:.0f} kB, {len(data)} arrays)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
