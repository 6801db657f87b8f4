"""Generate the shipped demonstrations of every task and measure how they survive ManiSkill's
replay tool: control conversion to pd_ee_delta_pos, pd_ee_delta_pose, pd_joint_delta_pos, and
replay from env states. Writes demos/<env-id>/scripted/trajectory.{h5,json} and demos/REPORT.md.

    python -m rlman_ms.demos.build_all [--num-episodes 50] [--env-ids ...]
"""
from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import rlman_ms
from rlman_ms.demos.generate import generate
from rlman_ms.utils.files import atomic_write_text

CONVERSIONS = (("pd_ee_delta_pos", []), ("pd_ee_delta_pose", []), ("pd_joint_delta_pos", []), ("env states", ["--use-env-states"]))


def replay(h5: Path, target: str, extra: list) -> tuple[int, int]:
    cmd = [sys.executable, "-m", "mani_skill.trajectory.replay_trajectory", "--traj-path", str(h5), "-o", "state"]
    cmd += (["-c", target] if target != "env states" else []) + extra + ["--save-traj"]
    out = subprocess.run(cmd, capture_output=True, text=True)
    m = re.search(r"Replayed (\d+) episodes, (\d+)/", out.stdout + out.stderr)
    if not m:
        raise RuntimeError(f"replay failed: {' '.join(cmd)}\n{out.stderr[-2000:]}")
    return int(m.group(2)), int(m.group(1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-episodes", type=int, default=50)
    parser.add_argument("--env-ids", nargs="*", default=list(rlman_ms.ENV_IDS))
    parser.add_argument("--root", default="demos")
    parser.add_argument("--overwrite", action="store_true", help="replace the trajectories already under --root")
    args = parser.parse_args(argv)
    unknown = [e for e in args.env_ids if e not in rlman_ms.ENV_IDS]
    if unknown:
        parser.error(f"unknown env ids {unknown}: rlman_ms envs are {list(rlman_ms.ENV_IDS)}")
    existing = [str(Path(args.root) / e / "scripted" / "trajectory.h5") for e in args.env_ids
                if (Path(args.root) / e / "scripted" / "trajectory.h5").exists()]
    if existing and not args.overwrite:
        parser.exit(2, f"{parser.prog}: error: {existing[0]} exists (and {len(existing) - 1} more); pass --overwrite to rebuild\n")
    rows = []
    for env_id in args.env_ids:
        out = Path(args.root) / env_id / "scripted"
        res = generate(env_id, args.num_episodes, out, overwrite=args.overwrite)
        h5 = out / "trajectory.h5"
        cells = []
        for target, extra in CONVERSIONS:
            ok, n = replay(h5, target, extra)
            cells.append(f"{ok}/{n} ({100 * ok / n:.0f} %)")
        for conv in out.glob("trajectory.*.*.h5"):  # converted copies are not shipped
            conv.unlink()
            conv.with_suffix(".json").unlink()
        size = (h5.stat().st_size + h5.with_suffix(".json").stat().st_size) / 1e6
        rows.append(f"| {env_id} | {res['kept']}/{res['tried']} | " + " | ".join(cells) + f" | {size:.2f} MB |")
        print(rows[-1], flush=True)
    head = ("| task | expert kept / tried | -> pd_ee_delta_pos | -> pd_ee_delta_pose | -> pd_joint_delta_pos | "
            "replay from env states | files |\n|---|---|---|---|---|---|---|")
    report = atomic_write_text(Path(args.root) / "REPORT.md", "Demonstrations: recorded in pd_joint_pos with env states (default randomisation, "
                      "attach grasp), replayed with python -m mani_skill.trajectory.replay_trajectory "
                      "-o state -c <mode> --save-traj.\n\n" + head + "\n" + "\n".join(rows) + "\n")
    print(report.read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
