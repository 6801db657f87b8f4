from rlman_ms.envs.reach_target import RlmanReachTargetEnv
from rlman_ms.envs.reach_rail import RlmanReachRailEnv

__all__ = ["RlmanReachTargetEnv", "RlmanReachRailEnv"]
