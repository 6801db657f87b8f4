from rlman_ms.envs.reach_target import RlmanReachTargetEnv
from rlman_ms.envs.reach_rail import RlmanReachRailEnv
from rlman_ms.envs.pick_rail import RlmanPickRailEnv
from rlman_ms.envs.pick_place_rail import RlmanPickPlaceRailEnv
from rlman_ms.envs.pick_place_rail_obstacles import RlmanPickPlaceRailObstaclesEnv
from rlman_ms.envs.retrieve_rail_kidney import RlmanRetrieveRailKidneyEnv

__all__ = ["RlmanReachTargetEnv", "RlmanReachRailEnv", "RlmanPickRailEnv", "RlmanPickPlaceRailEnv", "RlmanPickPlaceRailObstaclesEnv", "RlmanRetrieveRailKidneyEnv"]
