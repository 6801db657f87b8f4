"""Throughput benchmark: env steps per second of every rlman task beside ManiSkill's
PickCube-v1, measured in the same run on the same machine.

    python -m rlman_ms.bench                 # full table (CPU sim)
    python -m rlman_ms.bench --steps 300     # quicker
    python -m rlman_ms.bench --sim-backend physx_cuda --num-envs 1024   # GPU sim (state only)

Configurations: state obs in pd_ee_delta_pos and in pd_joint_delta_pos (one env, one
process), rgb obs in pd_ee_delta_pos (the 320 x 240 endoscope; PickCube-v1: its own cameras),
the paper's 64 x 64 grey image (rlman_ms.wrappers.EndoscopeGreyWrapper, the rgb render plus the
conversion), and 2 subprocess envs (gymnasium AsyncVectorEnv, forkserver; fork deadlocks once
SAPIEN is initialised) with state obs in pd_ee_delta_pos. Ratios compare each task with
PickCube-v1 in the same configuration. For the one-process state configurations the bench also
reports the PhysX share: the time spent in the scene's physics step over the time in env.step
(random, non-zero actions; the rest is Python and tensor work around PhysX). The table goes to
stdout with the machine (CPU model, cores, torch threads) above it.

    python -m rlman_ms.bench --frame-breakdown   # where an endoscope frame's time goes

prints, per task, the time of one endoscope capture at several resolutions, and at 320 x 240
with only the robot visible (the scene's actors hidden): what a frame costs per pixel and per
object on this renderer.
"""
from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import time

import gymnasium as gym
import torch

from rlman_ms.utils.files import atomic_write_json

REFERENCE = "PickCube-v1"
CONFIGS = (
    # name, obs mode, control mode, processes
    ("state/ee_delta_pos", "state", "pd_ee_delta_pos", 1),
    ("state/joint_delta_pos", "state", "pd_joint_delta_pos", 1),
    ("rgb/ee_delta_pos", "rgb", "pd_ee_delta_pos", 1),
    ("grey64/ee_delta_pos", "grey64", "pd_ee_delta_pos", 1),
    ("2proc/state/ee_delta_pos", "state", "pd_ee_delta_pos", 2),
)


def _make(env_id: str, obs_mode: str, control_mode: str, **kw):
    import mani_skill.envs  # noqa: F401
    import rlman_ms  # noqa: F401
    from mani_skill.utils.wrappers.gymnasium import CPUGymWrapper

    grey = obs_mode == "grey64"
    obs_mode = "rgb" if grey else obs_mode
    render_backend = "gpu" if "rgb" in obs_mode else "none"
    env = gym.make(env_id, obs_mode=obs_mode, control_mode=control_mode, render_backend=render_backend, **kw)
    if grey:
        from rlman_ms.wrappers import EndoscopeGreyWrapper

        return EndoscopeGreyWrapper(env, camera=None if env_id == REFERENCE else "endoscope")
    return CPUGymWrapper(env) if kw.get("num_envs", 1) == 1 else env


class _Maker:
    """Picklable env factory for subprocess workers."""

    def __init__(self, env_id, obs_mode, control_mode):
        self.args = (env_id, obs_mode, control_mode)

    def __call__(self):
        return _make(*self.args)


def machine() -> dict:
    """What the figures were measured on."""
    import os
    import platform

    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            model = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return dict(cpu=model, cores=os.cpu_count(), torch_threads=torch.get_num_threads(), torch=torch.__version__)


def bench_single(env_id: str, obs_mode: str, control_mode: str, steps: int, seed: int = 0) -> tuple[float, float]:
    """(env steps per second, share of env.step spent in the physics step)."""
    env = _make(env_id, obs_mode, control_mode)
    env.action_space.seed(seed)
    env.reset(seed=seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    for a in actions[:20]:  # warm-up
        env.step(a)
    scene = env.unwrapped.scene
    physics_step, in_physics = scene.step, [0.0]

    def timed_step():
        t0 = time.perf_counter()
        physics_step()
        in_physics[0] += time.perf_counter() - t0

    scene.step = timed_step  # env.step calls scene.step() once per substep
    t = time.perf_counter()
    for a in actions:
        out = env.step(a)
        if bool(out[2]) or bool(out[3]):
            env.reset()
    total = time.perf_counter() - t
    scene.step = physics_step
    env.close()
    return steps / total, in_physics[0] / total


def bench_subproc(env_id: str, obs_mode: str, control_mode: str, steps: int, processes: int, seed: int = 0) -> float:
    venv = gym.vector.AsyncVectorEnv([_Maker(env_id, obs_mode, control_mode) for _ in range(processes)], context="forkserver")
    venv.action_space.seed(seed)
    venv.reset(seed=seed)
    for _ in range(10):
        venv.step(venv.action_space.sample())
    t = time.perf_counter()
    for _ in range(steps // processes):
        venv.step(venv.action_space.sample())  # autoreset inside the vector env
    rate = (steps // processes) * processes / (time.perf_counter() - t)
    venv.close()
    return rate


def bench_gpu(env_id: str, num_envs: int, steps: int, control_mode: str) -> float:
    env = gym.make(env_id, obs_mode="state", control_mode=control_mode, num_envs=num_envs, sim_backend="physx_cuda", render_backend="none")
    env.reset(seed=0)
    low = torch.as_tensor(env.action_space.low, device=env.unwrapped.device)
    high = torch.as_tensor(env.action_space.high, device=env.unwrapped.device)
    for _ in range(5):
        env.step(low + (high - low) * torch.rand_like(low))
    torch.cuda.synchronize()
    t = time.perf_counter()
    for _ in range(steps):
        env.step(low + (high - low) * torch.rand_like(low))
    torch.cuda.synchronize()
    rate = steps * num_envs / (time.perf_counter() - t)
    env.close()
    return rate


FRAME_SIZES = ((64, 64), (128, 128), (320, 240), (640, 480))


def frame_breakdown(env_id: str, captures: int = 50) -> dict[str, float]:
    """Milliseconds per endoscope capture (render + readback) at FRAME_SIZES, and at 320 x 240
    with the scene's actors hidden (the robot alone)."""
    import sapien

    def capture_ms(cam) -> float:
        for _ in range(3):
            cam.capture()
        t = time.perf_counter()
        for _ in range(captures):
            cam.capture()
        return 1e3 * (time.perf_counter() - t) / captures

    out = {}
    for width, height in FRAME_SIZES:
        env = gym.make(env_id, obs_mode="rgb", render_backend="gpu", sensor_configs=dict(width=width, height=height))
        env.reset(seed=0)
        scene = env.unwrapped.scene
        cam = scene.sensors["endoscope"]
        scene.update_render()
        out[f"{width}x{height}"] = capture_ms(cam)
        if (width, height) == (320, 240):
            for actor in scene.actors.values():
                for entity in actor._objs:
                    body = entity.find_component_by_type(sapien.render.RenderBodyComponent)
                    if body is not None:
                        body.visibility = 0.0
            scene.update_render()
            out["320x240 robot only"] = capture_ms(cam)
        env.close()
    return out


def main(argv=None) -> int:
    import rlman_ms

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1000, help="env steps per state configuration")
    parser.add_argument("--rgb-steps", type=int, default=300, help="env steps per rgb configuration")
    parser.add_argument("--env-ids", nargs="*", default=list(rlman_ms.ENV_IDS), choices=list(rlman_ms.ENV_IDS), metavar="ENV_ID")
    parser.add_argument("--configs", nargs="*", default=[c[0] for c in CONFIGS], choices=[c[0] for c in CONFIGS],
                        metavar="CONFIG", help="subset of configuration names")
    parser.add_argument("--sim-backend", default="physx_cpu")
    parser.add_argument("--num-envs", type=int, default=1024, help="GPU sim only")
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--frame-breakdown", action="store_true",
                        help="instead of the table: ms per endoscope capture by resolution and with the robot alone")
    args = parser.parse_args(argv)
    if args.frame_breakdown:
        import mani_skill.envs  # noqa: F401

        rows = {env_id: frame_breakdown(env_id) for env_id in args.env_ids}
        names = list(next(iter(rows.values())))
        print("ms per endoscope capture:\n\n| env | " + " | ".join(names) + " |")
        print("|" + "---|" * (len(names) + 1))
        for env_id, row in rows.items():
            print(f"| {env_id} | " + " | ".join(f"{row[n]:.2f}" for n in names) + " |")
        if args.json:
            atomic_write_json(args.json, dict(machine=machine(), capture_ms=rows))
        return 0

    results: dict[str, dict[str, float]] = {}
    shares: dict[str, dict[str, float]] = {}
    info = machine()
    print(f"machine: {info['cpu']}, {info['cores']} cores, torch {info['torch']} with {info['torch_threads']} threads", flush=True)
    if args.sim_backend == "physx_cuda":
        for env_id in [REFERENCE, *args.env_ids]:
            results[env_id] = {}
            for cm in ("pd_joint_delta_pos", "pd_ee_delta_pos"):
                results[env_id][f"gpu{args.num_envs}/state/{cm}"] = bench_gpu(env_id, args.num_envs, max(args.steps // 10, 50), cm)
                print(env_id, cm, f"{results[env_id][f'gpu{args.num_envs}/state/{cm}']:.0f} steps/s", flush=True)
    else:
        configs = [c for c in CONFIGS if c[0] in args.configs]
        for env_id in [REFERENCE, *args.env_ids]:
            results[env_id], shares[env_id] = {}, {}
            for name, obs_mode, cm, procs in configs:
                steps = args.rgb_steps if obs_mode in ("rgb", "grey64") else args.steps
                if procs == 1:
                    rate, share = bench_single(env_id, obs_mode, cm, steps)
                    if obs_mode == "state":
                        shares[env_id][name] = share
                else:
                    rate = bench_subproc(env_id, obs_mode, cm, steps, procs)
                results[env_id][name] = rate
                print(f"{env_id:34s} {name:26s} {rate:8.1f} steps/s", file=sys.stderr, flush=True)
    names = list(next(iter(results.values())).keys())
    ref = results[REFERENCE]
    header = "| env | " + " | ".join(names) + " |"
    print(header)
    print("|" + "---|" * (len(names) + 1))
    for env_id, row in results.items():
        cells = []
        for n in names:
            cell = f"{row[n]:.0f}"
            if env_id != REFERENCE:
                cell += f" ({row[n] / ref[n]:.2f}x)"
            cells.append(cell)
        print(f"| {env_id} | " + " | ".join(cells) + " |")
    share_names = [n for n in names if any(n in s for s in shares.values())]
    if share_names:
        print("\nPhysX share of env.step (time in the scene's physics step / time in env.step):\n")
        print("| env | " + " | ".join(share_names) + " |")
        print("|" + "---|" * (len(share_names) + 1))
        for env_id, row in shares.items():
            print(f"| {env_id} | " + " | ".join(f"{100 * row[n]:.0f} %" for n in share_names) + " |")
    if args.json:
        atomic_write_json(args.json, dict(machine=info, steps_per_s=results, physx_share=shares))
    return 0


if __name__ == "__main__":
    mp.set_start_method("forkserver", force=True)
    sys.exit(main())
