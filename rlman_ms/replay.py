"""ManiSkill's trajectory replay tool with the rlman_ms tasks registered.

    python -m rlman_ms.replay --traj-path demos/RlmanPickRail-v1/scripted/trajectory.h5 \\
        -o state -c pd_ee_delta_pos --save-traj

Same arguments as python -m mani_skill.trajectory.replay_trajectory (which also works on our
files directly: their env id carries the rlman_ms: module prefix).
"""
import multiprocessing as mp

import rlman_ms  # noqa: F401  registers the tasks, also in spawned workers (-n N)
from mani_skill.trajectory.replay_trajectory import main, parse_args

if __name__ == "__main__":
    mp.set_start_method("spawn", force=True)
    main(parse_args())
