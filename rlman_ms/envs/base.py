"""What all rlman tasks share: the PSM at the RCM over a table, the endoscope, the sampling
volumes, the normalised state, the paper's sparse reward and input checking."""
from __future__ import annotations

from typing import Any, Optional, Sequence, Union

import gymnasium as gym
import numpy as np
import sapien
import torch

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.building import actors
from mani_skill.utils.structs.pose import Pose
from mani_skill.utils.structs.types import DefaultMaterialsConfig, SceneConfig, SimConfig

from rlman_ms import geometry as geo
from rlman_ms import randomization as rnd
from rlman_ms.robot import kinematics as kin
from rlman_ms.robot.psm import CONTROL_MODES, DVRKPSM, home_qpos
from rlman_ms.utils.cache import StepCache



OPTION_RANGES = dict(
    workspace_half_size=(0.005, geo.WORKSPACE_HALF_SIZE),
    step_size=(0.0005, 0.01),
    success_threshold=(0.0005, 0.01),
)
"""Allowed values (metres, inclusive) of the geometry options. omega beyond 5 cm samples targets
the PSM cannot reach from its RCM (docs/randomisation.md: +-5 cm needs up to 50 deg of pitch, the limit is 53);
sigma beyond 1 cm per 50 ms step outruns the joints' speed; a success radius beyond 1 cm is
wider than the rail's width and the grasp sensor's range."""


def metres_option(name: str, value) -> float:
    """A geometry option as a float, or a ValueError naming it, its value and OPTION_RANGES."""
    lo, hi = OPTION_RANGES[name]
    number = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if not number or not np.isfinite(value) or not lo <= float(value) <= hi:
        raise ValueError(f"{name} must be a number of metres in [{lo}, {hi}], got {value!r}")
    return float(value)


def _check_modes(kwargs: dict, reward_modes: Sequence[str]) -> None:
    """ManiSkill's own checks of these modes are assertions (gone under python -O) or
    NotImplementedError: a ValueError naming the valid values instead."""
    from mani_skill.envs.utils.observations import ALL_VISUAL_TEXTURES

    control_mode = kwargs.get("control_mode")
    if control_mode is not None and control_mode not in CONTROL_MODES:
        raise ValueError(f"unknown control_mode {control_mode!r}: valid modes are {list(CONTROL_MODES)}")
    reward_mode = kwargs.get("reward_mode")
    if reward_mode is not None and reward_mode not in reward_modes:
        raise ValueError(f"unknown reward_mode {reward_mode!r}: valid modes are {list(reward_modes)}")
    obs_mode = kwargs.get("obs_mode")
    if obs_mode is not None:
        whole = ("state", "state_dict", "none", "sensor_data", "rgbd", "pointcloud")
        parts = ("state", "state_dict", "none", "pointcloud", *ALL_VISUAL_TEXTURES)
        if not isinstance(obs_mode, str) or (obs_mode not in whole and not all(p in parts for p in obs_mode.split("+"))):
            raise ValueError(f"unknown obs_mode {obs_mode!r}: valid modes are {list(whole)} or textures "
                             f"{list(ALL_VISUAL_TEXTURES)} joined by '+' (e.g. 'rgb+depth', 'state+rgb')")


class RlmanBaseEnv(BaseEnv):
    """Base of the rlman tasks. Options beyond ManiSkill's BaseEnv:

    randomization: a preset "E1".."E6" or a list of variables (rlman_ms.randomization).
    volume: "full", "train" or "test" (the held-out octant x, y, z > p_home).
    workspace_half_size: omega in metres (default 0.05); states are (p - p_home) / omega.
    step_size: sigma in metres, the tool step at |action| = 1 (default 0.005).
    success_threshold: metres (default 0.003).
    """

    SUPPORTED_ROBOTS = ["dvrk_psm"]
    SUPPORTED_REWARD_MODES = ("normalized_dense", "dense", "sparse", "none")
    MIN_TCP_DEPTH = kin.MIN_CARTESIAN_DEPTH
    """How close to the RCM (metres) the end-effector control modes let the tcp come."""
    TASK_VARIABLES: tuple = ()
    DEFAULT_RANDOMIZATION: tuple = ()
    DENSE_REWARD_SCALE = 1.0
    """Largest value of compute_dense_reward; normalized_dense divides by it."""
    agent: DVRKPSM

    def __init__(
        self,
        *args,
        robot_uids: str = "dvrk_psm",
        randomization: Union[str, Sequence[str], None] = None,
        volume: str = "full",
        workspace_half_size: float = geo.WORKSPACE_HALF_SIZE,
        step_size: float = geo.DEFAULT_STEP_SIZE,
        success_threshold: float = geo.SUCCESS_THRESHOLD,
        **kwargs,
    ):
        if robot_uids != "dvrk_psm":
            raise ValueError(f"unknown robot_uids {robot_uids!r}: rlman tasks support only {self.SUPPORTED_ROBOTS}")
        _check_modes(kwargs, self.SUPPORTED_REWARD_MODES)
        self.randomized = rnd.parse_randomization(randomization, self.TASK_VARIABLES, self.DEFAULT_RANDOMIZATION)
        self.volume = rnd.check_volume(volume)
        self.workspace_half_size = metres_option("workspace_half_size", workspace_half_size)
        self.step_size = metres_option("step_size", step_size)
        self.success_threshold = metres_option("success_threshold", success_threshold)
        self.point_lo, self.point_hi = rnd.point_box(self.workspace_half_size)
        self.tool_lo, self.tool_hi = rnd.point_box(self.workspace_half_size, geo.TOOL_START_MIN_HEIGHT)
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self):
        # Millimetre parts: a 1 mm contact offset (ManiSkill's 2 cm default would make the jaws
        # touch a 10 mm rail from afar), more solver iterations for stable small contacts.
        return SimConfig(
            sim_freq=200,
            control_freq=20,
            scene_config=SceneConfig(
                contact_offset=0.001,
                rest_offset=0.0,
                solver_position_iterations=20,
                solver_velocity_iterations=2,
                bounce_threshold=0.05,
                sleep_threshold=1e-5,
            ),
            default_materials_config=DefaultMaterialsConfig(static_friction=0.6, dynamic_friction=0.6, restitution=0.0),
        )

    @staticmethod
    def endoscope_camera(eye=geo.ENDOSCOPE_EYE, target=geo.ENDOSCOPE_TARGET) -> CameraConfig:
        """The endoscope's camera (intrinsics: docs/tasks.md, "Observations") looking from eye at target."""
        pose = sapien_utils.look_at(eye=eye, target=target)
        return CameraConfig("endoscope", pose, geo.ENDOSCOPE_WIDTH, geo.ENDOSCOPE_HEIGHT, geo.ENDOSCOPE_FOVY,
                            geo.ENDOSCOPE_NEAR, geo.ENDOSCOPE_FAR)

    @property
    def _default_sensor_configs(self):
        return [self.endoscope_camera()]

    @property
    def _default_human_render_camera_configs(self):
        pose = sapien_utils.look_at(eye=[0.22, -0.26, 0.22], target=[0.0, 0.0, 0.03])
        return CameraConfig("render_camera", pose, 512, 512, 0.6, 0.01, 2.0)

    def _load_agent(self, options: dict):
        # Built directly (not by uid) so that the step size reaches the controller configs.
        self.agent = DVRKPSM(
            self.scene, self._control_freq, self._control_mode,
            initial_pose=sapien.Pose(p=geo.RCM_POS), ee_step_size=self.step_size,
            min_tcp_depth=self.MIN_TCP_DEPTH,
        )
        self.step_cache = StepCache()
        self.agent.step_cache = self.step_cache

    def _load_scene(self, options: dict):
        half = geo.TABLE_HALF_SIZE
        self.table = actors.build_box(
            self.scene, half_sizes=list(half), color=[0.85, 0.80, 0.75, 1], name="table",
            body_type="static", initial_pose=sapien.Pose(p=[0, 0, geo.TABLE_TOP_Z - half[2]]),
        )
        self._home_pos = torch.tensor(geo.HOME_POS, dtype=torch.float32, device=self.device)
        self._home_qpos = torch.tensor(home_qpos(), dtype=torch.float32, device=self.device)
        self._active_joint_idx = torch.arange(len(self._home_qpos), device=self.device, dtype=torch.int32)

    def _load_target(self, color, fixed_pos):
        """The 5 mm goal sphere: visual only, kinematic, seen by the endoscope."""
        self._fixed_target_pos = torch.tensor(fixed_pos, dtype=torch.float32, device=self.device)
        self.target = actors.build_sphere(
            self.scene, radius=geo.TARGET_RADIUS, color=color, name="target",
            body_type="kinematic", add_collision=False, initial_pose=sapien.Pose(p=list(fixed_pos)),
        )

    def _place_target(self, env_idx: torch.Tensor):
        if "target" in self.randomized:
            goal = self.sample_point(self._episode_uniforms["target"])
        else:
            goal = self._fixed_target_pos.expand(len(env_idx), 3)
        self.target.set_pose(Pose.create_from_pq(goal))

    # ------------------------------------------------------------------ episode
    def _draw_uniforms(self, env_idx: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per-env seeded uniforms (same on CPU and GPU), one block per variable."""
        total = sum(n for _, n in rnd.UNIFORMS_PER_RESET)
        u = self._batched_episode_rng[env_idx].uniform(size=total)
        u = torch.as_tensor(np.asarray(u).reshape(len(env_idx), total), dtype=torch.float32, device=self.device)
        out, i = {}, 0
        for name, n in rnd.UNIFORMS_PER_RESET:
            out[name] = u[:, i:i + n]
            i += n
        return out

    def sample_point(self, u: torch.Tensor) -> torch.Tensor:
        """A target point in this env's volume from uniforms (B, 4)."""
        return rnd.sample_box(u, self.point_lo, self.point_hi, self.volume)

    def sample_tool_start(self, u: torch.Tensor) -> torch.Tensor:
        """A tool-tip start in this env's volume from uniforms (B, 4)."""
        return rnd.sample_box(u, self.tool_lo, self.tool_hi, self.volume)

    def sample_table_point(self, u: torch.Tensor) -> torch.Tensor:
        """An (x, y) point on the table in this env's volume from uniforms (B, 3)."""
        lo, hi = geo.HOME_POS[:2] - self.workspace_half_size, geo.HOME_POS[:2] + self.workspace_half_size
        return rnd.sample_box(u, lo, hi, self.volume)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        self._episode_uniforms = self._draw_uniforms(env_idx)
        b = len(env_idx)
        with torch.device(self.device):
            if "tool_pos" in self.randomized:
                tool_start = self.sample_tool_start(self._episode_uniforms["tool_pos"])
            else:
                tool_start = self._home_pos.expand(b, 3)
            self.set_tool_start(env_idx, tool_start)

    def set_tool_start(self, env_idx: torch.Tensor, tcp_pos: torch.Tensor):
        """Put the tcp at tcp_pos (world), tool pointing down as at home, jaws open."""
        b = len(env_idx)
        home = self._home_qpos.expand(b, -1)
        home_tcp = kin.tcp_pose_matrix(home[:, :6].double())
        target = tcp_pos.double() - torch.as_tensor(geo.RCM_POS, dtype=torch.float64, device=tcp_pos.device)
        arm = kin.inverse_kinematics(target, home_tcp[:, :3, :3], q_reference=home[:, :6].double()).float()
        qpos = torch.cat([arm, home[:, 6:]], dim=1)
        self.agent.robot.set_qpos(qpos)
        self.agent.robot.set_qvel(torch.zeros_like(qpos))
        robot = self.agent.robot
        robot.set_joint_drive_targets(qpos, robot.active_joints, self._active_joint_idx)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self):
        return self.judge(self.evaluation_inputs())

    def evaluation_inputs(self) -> dict:
        """What evaluate() judges, read from the scene once: (B, ...) tensors by name."""
        raise NotImplementedError

    def judge(self, state: dict) -> dict:
        """evaluate()'s tensor part: success, fail and the info terms from evaluation_inputs(),
        batched, reading no scene (tests/test_batched.py runs it on batches of states)."""
        raise NotImplementedError

    # ------------------------------------------------------------------ goals
    GOAL_OBS_KEYS: tuple = ()
    """Observation terms (obs["extra"] keys) that only restate the desired goal. The
    goal-conditioned wrapper (rlman_ms.learning) drops them: with HER the goal is relabelled and
    must come from desired_goal alone."""

    def goal_conditions(self, info: dict) -> dict:
        """Success conditions besides achieved_goal within success_threshold of desired_goal, as
        (B,) bools by name. success == (distance < threshold) & all conditions, exactly; the
        goal-conditioned wrapper appends them to the achieved goal (1 = met) so that its
        compute_reward needs nothing but the goals."""
        return {}

    GOAL_DIRECTION_TOLERANCE_DEG: Optional[float] = None
    """Tasks whose success also needs a direction within this angle of a goal direction (the
    kidney's base normal on the surface normal) set it and define goal_direction."""

    def goal_direction(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(achieved, desired): (B, 3) unit vectors that success needs within
        GOAL_DIRECTION_TOLERANCE_DEG of each other (angle_between_deg, exactly as evaluate()
        judges it). The goal-conditioned wrapper puts them in the goals after the points, so HER
        relabels the direction too instead of seeing only a 0/1 flag."""
        raise NotImplementedError(f"{type(self).__name__} has no goal direction")

    def achieved_goal(self) -> torch.Tensor:
        """(B, 3) the point the task brings to its goal (here the tool tip)."""
        return self.agent.tcp_pos

    def desired_goal(self) -> torch.Tensor:
        """(B, 3) where achieved_goal must go (goal-conditioned learning, HER)."""
        return self.goal_pos

    # ------------------------------------------------------------------ helpers
    def normalize_pos(self, p: torch.Tensor) -> torch.Tensor:
        """World position -> (p - p_home) / omega, the paper's state normalisation."""
        return (p - self._home_pos) / self.workspace_half_size

    @property
    def tool_tilt_deg(self) -> torch.Tensor:
        """Angle between the tool axis (along the jaws) and the table normal pointing down."""
        cos = (-self.agent.tool_axis[:, 2]).clamp(-1.0, 1.0)
        return torch.rad2deg(torch.arccos(cos))

    def _get_obs_extra(self, info: dict):
        return dict(
            tcp_pos=self.normalize_pos(self.agent.tcp_pos),
            tcp_quat=self.agent.tcp_pose.q,
            jaw_opening=self.agent.jaw_opening[:, None],
        )

    # ------------------------------------------------------------------ rewards
    def compute_sparse_reward(self, obs: Any, action: torch.Tensor, info: dict):
        # The paper's sparse reward: 0 on success, -1 otherwise.
        return info["success"].to(torch.float32) - 1.0

    def compute_normalized_dense_reward(self, obs: Any, action: torch.Tensor, info: dict):
        return self.compute_dense_reward(obs=obs, action=action, info=info) / self.DENSE_REWARD_SCALE

    # ------------------------------------------------------------------ env state
    def _get_task_state(self) -> dict:
        """Task variables that are not in the simulator (goal choices, attachments), (B, D) each."""
        return {}

    def _set_task_state(self, task: dict, env_idx) -> None:
        pass

    def get_state_dict(self):
        # ManiSkill's hook for task information: env states then restore the whole episode.
        state = super().get_state_dict()
        task = self._get_task_state()
        if task:
            state["task"] = task
        return state

    def set_state_dict(self, state: dict, env_idx: torch.Tensor = None):
        task = state.get("task")
        super().set_state_dict({k: v for k, v in state.items() if k != "task"}, env_idx)
        if task is not None:
            idx = slice(None) if env_idx is None else env_idx
            self._set_task_state({k: torch.as_tensor(v, device=self.device) for k, v in task.items()}, idx)

    def reset(self, seed=None, options=None):
        # Also seed gymnasium's env.np_random (BaseEnv keeps its own RNGs and skips it).
        if seed is not None:
            gym.Env.reset(self, seed=int(np.atleast_1d(seed)[0]))
        return super().reset(seed=seed, options=options)

    # ------------------------------------------------------------------ input checks
    def step(self, action):
        action = self._checked_action(action)
        try:
            return super().step(action)
        finally:
            self.step_cache.stop()  # poses are read afresh after the step (rlman_ms.utils.cache)

    def _after_control_step(self):
        # The scene stopped moving: pose reads are cached until step() returns. On the GPU sim
        # the poses are fetched first (ManiSkill fetches only after this hook).
        if self.gpu_sim_enabled:
            self.scene._gpu_fetch_all()
        self.step_cache.start()

    def _checked_action(self, action):
        """The action as a float tensor on the env's device, or a ValueError that names what is
        wrong with it, raised before anything in the env changes. Out-of-range values (inf
        included) are left to the agent, which clips them (rlman_ms.robot.psm.DVRKPSM)."""
        if action is None:
            return None
        if isinstance(action, dict):
            if "action" not in action:
                raise ValueError(f"a dict action needs the keys 'control_mode' and 'action', got {sorted(action)}")
            mode = action.get("control_mode", self.control_mode)
            if mode not in self.agent.supported_control_modes:
                raise ValueError(f"unknown control_mode {mode!r} in the action: valid modes are {list(self.agent.supported_control_modes)}")
            shape = self._action_shape(mode) if mode == self.control_mode else None
            return dict(action, action=self._as_action_tensor(action["action"], shape, mode))
        return self._as_action_tensor(action, self._action_shape(self.control_mode), self.control_mode)

    def _action_shape(self, control_mode: str) -> tuple:
        return tuple(self._orig_single_action_space.shape)

    def _as_action_tensor(self, action, single: Optional[tuple], control_mode: str) -> torch.Tensor:
        expected = "its action shape" if single is None else f"{single}" + (f" or {(self.num_envs, *single)}" if self.num_envs > 1 else "")
        tensor, dtype = _real_tensor(action, self.device)
        if tensor is None:
            raise ValueError(
                f"action must be real numbers (a numpy array, torch tensor, list or tuple) of shape {expected} "
                f"for control mode {control_mode!r}; got {type(action).__name__}" + (f" of dtype {dtype}" if dtype else ""))
        if single is not None and tuple(tensor.shape) not in (single, (self.num_envs, *single)):
            raise ValueError(f"action has shape {tuple(tensor.shape)}; control mode {control_mode!r} expects {expected}")
        if bool(torch.isnan(tensor).any()):
            raise ValueError(f"action contains NaN: {action}")
        return tensor


def _real_tensor(action, device) -> tuple[Optional[torch.Tensor], Optional[str]]:
    """(float32 tensor on device, None) for an array-like of real numbers (any int or float
    dtype); (None, its dtype or None) for anything else (bools, complex numbers, strings)."""
    if isinstance(action, torch.Tensor):
        if action.is_complex() or action.dtype == torch.bool:
            return None, str(action.dtype)
        return action.to(device=device, dtype=torch.float32), None
    try:
        array = np.asarray(action)
    except (TypeError, ValueError):  # ragged sequences
        return None, None
    if array.dtype.kind not in "iuf":
        return None, str(array.dtype)
    return torch.as_tensor(array.astype(np.float32, copy=False), device=device), None
