"""What the image reach policy can see: how much the paper's 64 x 64 grey endoscope frame of
RlmanReachTarget-v1 changes when the target moves by a few millimetres along the endoscope's
view ray (depth) and sideways, over many target positions.

    python -m baselines.image_observability --out results

Writes <out>/image_observability.csv (one row per target position and shift) and prints the
summary; with --views two_views (the closer endoscope and the side camera, two channels) it writes
<out>/image_observability_two_views.csv, the view ray being the closer endoscope's. A shift that leaves the frame unchanged cannot be told apart by any image policy, so
the share of unchanged frames at 3 mm bounds what image-only reach can reach at a 3 mm threshold.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from mani_skill.utils.structs.pose import Pose
from tqdm import tqdm

from rlman_ms import geometry as geo
from rlman_ms.envs.reach_target import RlmanReachTargetEnv
from rlman_ms.learning import make_env
from rlman_ms.utils.files import atomic_write_csv

SHIFTS_MM = (3, 5, 10, 20)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--targets", type=int, default=20, help="target positions (episode seeds 0..N-1)")
    p.add_argument("--size", type=int, default=64, help="frame size (the paper's 64)")
    p.add_argument("--views", default="endoscope", choices=list(RlmanReachTargetEnv.VIEWS), help="RlmanReachTarget-v1's cameras")
    p.add_argument("--out", default="results")
    args = p.parse_args(argv)

    two = args.views == "two_views"
    env = make_env("RlmanReachTarget-v1", "image", image_size=args.size, control_mode="pd_ee_delta_pos",
                   **(dict(views="two_views") if two else {}))
    u = env.unwrapped
    eye = np.asarray(geo.CLOSE_ENDOSCOPE_EYE if two else geo.ENDOSCOPE_EYE, dtype=np.float64)

    def frame(pos):
        u.target.set_pose(Pose.create_from_pq(torch.as_tensor(np.asarray(pos, dtype=np.float32)[None])))
        return env.env.observation(u.get_obs(u.get_info()))[0].cpu().numpy().astype(np.int32)  # H x W x cameras

    rows = []
    for seed in tqdm(range(args.targets), desc="targets", unit="target"):
        env.reset(seed=seed)
        target = u.target.pose.p[0].cpu().numpy().astype(np.float64)
        ray = (target - eye) / np.linalg.norm(target - eye)
        side = np.cross(ray, [0.0, 0.0, 1.0])
        side /= np.linalg.norm(side)
        base = frame(target)
        for mm in SHIFTS_MM:
            for direction, vec in (("view_ray", ray), ("sideways", side)):
                diff = np.abs(frame(target + mm / 1000.0 * vec) - base)
                rows.append(dict(seed=seed, shift_mm=mm, direction=direction, max_grey_change=int(diff.max()),
                                 pixels_changed=int((diff > 0).sum()), distance_to_camera_m=round(float(np.linalg.norm(target - eye)), 4)))
    env.close()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_csv(out / ("image_observability_two_views.csv" if two else "image_observability.csv"), rows)
    dist = np.mean([r["distance_to_camera_m"] for r in rows])
    print(f"{args.size} x {args.size} frame ({args.views}), target about {dist:.2f} m from the endoscope: "
          f"{dist * geo.ENDOSCOPE_FOVY / args.size * 1000:.1f} mm per pixel (vertical), "
          f"{dist * geo.ENDOSCOPE_FOVY * geo.ENDOSCOPE_WIDTH / geo.ENDOSCOPE_HEIGHT / args.size * 1000:.1f} mm (horizontal)")
    print("| shift | direction | frames unchanged | mean pixels changed | mean max grey change |")
    print("|---|---|---|---|---|")
    for mm in SHIFTS_MM:
        for direction in ("view_ray", "sideways"):
            sel = [r for r in rows if r["shift_mm"] == mm and r["direction"] == direction]
            unchanged = sum(r["max_grey_change"] == 0 for r in sel)
            print(f"| {mm} mm | {direction} | {unchanged}/{len(sel)} | {np.mean([r['pixels_changed'] for r in sel]):.1f} | "
                  f"{np.mean([r['max_grey_change'] for r in sel]):.1f} |")
    return rows


if __name__ == "__main__":
    main()
