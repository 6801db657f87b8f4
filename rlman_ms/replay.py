"""ManiSkill's trajectory replay tool with the rlman_ms tasks registered.

    python -m rlman_ms.replay --traj-path demos/RlmanPickRail-v1/scripted/trajectory.h5 \\
        -o state -c pd_ee_delta_pos --save-traj

Same arguments as python -m mani_skill.trajectory.replay_trajectory (which also works on our
files directly: their env id carries the rlman_ms: module prefix).
"""
import multiprocessing as mp
import sys

import rlman_ms  # noqa: F401  registers the tasks, also in spawned workers (-n N)
from mani_skill.trajectory.replay_trajectory import main, parse_args


def checked_args(argv=None):
    """The tool's arguments, with the trajectory file checked first (missing, corrupt, or not
    an rlman_ms file: one line naming the problem, exit status 2)."""
    from rlman_ms.demos import DemoFileError, load_trajectories

    args = parse_args(argv)
    try:
        load_trajectories(args.traj_path).close()
    except DemoFileError as e:
        sys.exit(f"rlman_ms.replay: error: {e}")
    return args


if __name__ == "__main__":
    mp.set_start_method("spawn", force=True)
    main(checked_args())
