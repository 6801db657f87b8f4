"""The learning interface: single-process numpy envs for Stable-Baselines3 and the
goal-conditioned form that HER needs.

    from rlman_ms.learning import make_env
    env = make_env("RlmanPickRail-v1", kind="goal", reward_mode="sparse")

kind="state": flat float32 state vector; kind="goal": Dict(observation, achieved_goal,
desired_goal) with a vectorised compute_reward; kind="image": the paper's 64 x 64 grey
endoscope frame (uint8, H x W x 1; one channel per camera where the task has more, e.g.
RlmanReachTarget-v1 with views="two_views"). Every kind is one ManiSkill env (num_envs=1, physx_cpu) with
numpy in and out and no batch dimension; parallelism on a CPU is several processes
(make_vec_env, SB3's SubprocVecEnv with forkserver).

Goals: achieved_goal = the task's achieved point (3, metres), then, for a task whose success
needs a direction aligned (the kidney's base normal, env.goal_direction), the achieved unit
vector (3), then its other success conditions (env.goal_conditions, 1 = met); desired_goal = the
goal point, the goal direction, and ones. compute_reward(achieved, desired) = 0 where the points
lie within success_threshold, the directions within GOAL_DIRECTION_TOLERANCE_DEG and every
achieved condition is at least the desired one, else -1: on un-relabelled transitions this is
the env's sparse reward exactly, and it reads nothing but its goal arguments, so HER's relabelled
goals get the right reward. (The old rlman's PickRail reward read the live grasp state instead.)
A direction is a goal part rather than a 0/1 condition so that HER relabels it too: a relabelled
goal then says which way the base was turned, where a flag would only say "not parallel".
"""
from __future__ import annotations

from typing import Optional

import gymnasium as gym
import numpy as np
import torch
from mani_skill.utils.common import flatten_state_dict

import rlman_ms  # noqa: F401  (registers the envs)
from rlman_ms.demos import index_state, load_trajectories
from rlman_ms.utils.quat import angle_between_deg
from rlman_ms.wrappers import EndoscopeGreyWrapper, ObstacleShieldWrapper, below_action_wrappers

KINDS = ("state", "goal", "image")


def _scalar(v):
    """A (1,)-batched tensor / array -> numpy scalar or array without the batch dimension."""
    if isinstance(v, torch.Tensor):
        v = v.detach().cpu().numpy()
    if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == 1:
        v = v[0]
    if isinstance(v, np.ndarray) and v.ndim == 0:
        v = v.item()
    return v


def _unbatch_info(info: dict) -> dict:
    out = {}
    for k, v in info.items():
        out[k] = _unbatch_info(v) if isinstance(v, dict) else _scalar(v)
    if "success" in out:
        out["is_success"] = bool(out["success"])  # SB3's name for it
    return out


def _unbatched_space(space: gym.spaces.Box) -> gym.spaces.Box:
    return gym.spaces.Box(space.low[0], space.high[0], space.shape[1:], dtype=space.dtype)


class _SingleEnv(gym.Wrapper):
    """Common part: one CPU ManiSkill env -> numpy, no batch dim; optional fixed-length episodes."""

    def __init__(self, env: gym.Env, ignore_terminations: bool = False, fail_ends_episode: bool = False):
        super().__init__(env)
        u = env.unwrapped
        if u.num_envs != 1 or u.gpu_sim_enabled:
            raise ValueError(f"{type(self).__name__} wraps one CPU env (num_envs=1, physx_cpu); got num_envs={u.num_envs}, "
                             f"sim_backend={u.backend.sim_backend!r}. For many envs use make_vec_env (processes).")
        self.ignore_terminations = ignore_terminations
        self.fail_ends_episode = fail_ends_episode
        self.action_space = u.single_action_space

    def _flags(self, terminated, truncated, info):
        """ignore_terminations: success does not end an episode (HER's fixed-length episodes);
        with fail_ends_episode a fail (a collision with an obstacle, the rail off the table)
        still does, as the tasks define it. A learner with a -1-per-step reward must then value
        that terminal transition as an absorbing failure (ddpg_her.py does), not as the end of
        the penalties: otherwise ending the episode by a collision pays."""
        if not self.ignore_terminations:
            term = bool(_scalar(terminated))
        else:
            term = self.fail_ends_episode and bool(_scalar(info.get("fail", False)))
        return term, bool(_scalar(truncated))


class FlatEnv(_SingleEnv):
    """A ManiSkill env with obs_mode="state" (or an image wrapper on top) as a plain
    gymnasium env for SB3."""

    def __init__(self, env: gym.Env, ignore_terminations: bool = False, fail_ends_episode: bool = False):
        super().__init__(env, ignore_terminations, fail_ends_episode)
        self.observation_space = _unbatched_space(env.observation_space)

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return _scalar(obs), _unbatch_info(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        term, trunc = self._flags(terminated, truncated, info)
        return _scalar(obs), float(_scalar(reward)), term, trunc, _unbatch_info(info)


FINE_SCALE = 0.01
"""Metres of the fine offset features, tanh(offset / FINE_SCALE): about 3x the 3 mm success radius."""
FINE_OBS_KEYS = ("tcp_to_site",)
"""Observation terms (offsets in workspace units) besides the goal that a policy must drive to
within millimetres: the tool tip to the grasp site, where the rail is carried to a goal."""


class GoalEnvWrapper(_SingleEnv):
    """A ManiSkill env made with obs_mode="state_dict" as a goal-conditioned gymnasium env:
    Dict(observation, achieved_goal, desired_goal) and compute_reward (see the module doc).

    fine_scale (metres, None for none): the observation also gets tanh(offset / fine_scale) of
    each FINE_OBS_KEYS offset it holds, so the networks resolve the 4 mm grasp range.

    reward_threshold (metres, None: the task's success_threshold): the goal distance the reward
    counts as reached. A tighter one than the task's is a training device: the learner then
    aims inside the success radius with a margin, while info["success"] (what tests judge) stays
    the task's; the step reward is then compute_reward of the goals instead of the env's.

    obstacle_scale (metres, None for none; the obstacles task only): the observation also gets
    tanh(offset / obstacle_scale) of the offsets from the tool and the rail to each obstacle's
    nearest point (the task's obstacle_offsets()), so the networks resolve the clearances that
    decide a collision.

    collision_penalty (>= 0, for a task whose goal conditions include no_collision, the
    obstacles'): a step whose achieved goal has collided costs 1 + collision_penalty instead of 1.
    The sparse reward alone makes a colliding step cost what any step off the goal costs, so
    nothing teaches the policy that tests end at a collision; ending training episodes there
    instead (fail_ends_episode) values a collision as never reaching the goal, with which DDPG+HER
    learnt nothing on the obstacles (docs/learning.md). The penalty reads the achieved goal's own
    collision flag, so HER's relabelled goals keep it.

    other_post_flag (tasks whose goal conditions include grasped_at_site: the rail is carried):
    the goals get one more condition, not_other_post (the rail is not held by a post other than
    its grasp site). Success implies it, so the sparse reward of the task's goals is unchanged; it
    lets other_post_penalty see, from the goals alone, a step that holds the rail by another post.
    other_post_penalty (>= 0, needs other_post_flag): such a step costs 1 + other_post_penalty. A
    rail carried by another post still brings its site to a relabelled goal that copies the step's
    flags, which plain HER rewards; with a penalty of 1 such a goal pays what a miss does."""

    def __init__(self, env: gym.Env, ignore_terminations: bool = False, fine_scale: Optional[float] = FINE_SCALE,
                 fail_ends_episode: bool = False, reward_threshold: Optional[float] = None,
                 collision_penalty: float = 0.0, obstacle_scale: Optional[float] = None,
                 other_post_flag: bool = False, other_post_penalty: float = 0.0):
        super().__init__(env, ignore_terminations, fail_ends_episode)
        u = env.unwrapped
        if u.obs_mode != "state_dict":
            raise ValueError(f"GoalEnvWrapper needs obs_mode='state_dict', the env has {u.obs_mode!r}")
        if fine_scale is not None and not fine_scale > 0:
            raise ValueError(f"fine_scale must be positive metres or None, got {fine_scale}")
        self.fine_scale = fine_scale
        if obstacle_scale is not None:
            if not (np.isfinite(obstacle_scale) and obstacle_scale > 0):
                raise ValueError(f"obstacle_scale must be positive metres or None, got {obstacle_scale}")
            if not hasattr(u, "obstacle_offsets"):
                raise ValueError(f"obstacle_scale needs a task with obstacles (RlmanPickPlaceRailObstacles-v1), "
                                 f"not {u.spec.id if u.spec else u}")
        self.obstacle_scale = obstacle_scale
        task_threshold = float(u.success_threshold)
        if reward_threshold is not None and not 0.0 < reward_threshold <= task_threshold:
            raise ValueError(f"reward_threshold must lie in (0, {task_threshold}] m (the task's success_threshold), "
                             f"got {reward_threshold}")
        self.distance_threshold = task_threshold if reward_threshold is None else float(reward_threshold)
        info = u.get_info()
        self.other_post_flag = bool(other_post_flag)
        self.condition_names = tuple(u.goal_conditions(info))
        if self.other_post_flag:
            if "grasped_at_site" not in self.condition_names or "is_grasped" not in info:
                raise ValueError(f"other_post_flag needs a task that carries the rail by its grasp site (goal conditions "
                                 f"with grasped_at_site); {u.spec.id if u.spec else u} has {list(self.condition_names)}")
            self.condition_names = self.condition_names + ("not_other_post",)
        tol = u.GOAL_DIRECTION_TOLERANCE_DEG
        self.direction_tolerance_deg = None if tol is None else float(tol)
        self.flags_from = 3 if tol is None else 6  # goal index of the first condition flag: point (3), direction (3) if any
        self.goal_dim = self.flags_from + len(self.condition_names)
        if not (np.isfinite(collision_penalty) and collision_penalty >= 0.0):
            raise ValueError(f"collision_penalty must be a finite number >= 0, got {collision_penalty}")
        if collision_penalty and "no_collision" not in self.condition_names:
            raise ValueError(f"collision_penalty needs a task whose goal conditions include no_collision "
                             f"(RlmanPickPlaceRailObstacles-v1); {u.spec.id if u.spec else u} has {list(self.condition_names)}")
        self.collision_penalty = float(collision_penalty)
        self._collision_flag = self.flags_from + self.condition_names.index("no_collision") if collision_penalty else None
        if not (np.isfinite(other_post_penalty) and other_post_penalty >= 0.0):
            raise ValueError(f"other_post_penalty must be a finite number >= 0, got {other_post_penalty}")
        if other_post_penalty and not self.other_post_flag:
            raise ValueError("other_post_penalty needs other_post_flag (the goals' not_other_post condition)")
        self.other_post_penalty = float(other_post_penalty)
        self._other_post_flag = self.flags_from + self.condition_names.index("not_other_post") if other_post_penalty else None
        # the env's sparse reward uses the task's radius and no penalty
        self.own_reward = self.distance_threshold != task_threshold or bool(self.collision_penalty) or bool(self.other_post_penalty)
        if self.own_reward and u.reward_mode != "sparse":
            raise ValueError(f"reward_threshold, collision_penalty and other_post_penalty change the sparse reward; the env has "
                             f"reward_mode={u.reward_mode!r} (make it with reward_mode='sparse')")
        obs = self._goal_obs(u.get_obs(info), info)
        box = lambda x: gym.spaces.Box(-np.inf, np.inf, x.shape, dtype=np.float32)
        self.observation_space = gym.spaces.Dict({k: box(v) for k, v in obs.items()})

    def goals(self, info: dict) -> tuple[np.ndarray, np.ndarray]:
        """(achieved_goal, desired_goal) of the env's current state, info = env.get_info()."""
        u = self.env.unwrapped
        conditions = u.goal_conditions(info)
        if self.other_post_flag:
            conditions = dict(conditions, not_other_post=~(info["is_grasped"] & ~info["grasped_at_site"]))
        flags = [c.to(torch.float32)[:, None] for c in conditions.values()]
        achieved, desired = [u.achieved_goal().to(torch.float32)], [u.desired_goal().to(torch.float32)]
        if self.direction_tolerance_deg is not None:
            achieved_dir, desired_dir = u.goal_direction()
            achieved.append(achieved_dir.to(torch.float32))
            desired.append(desired_dir.to(torch.float32))
        achieved = torch.cat([*achieved, *flags], dim=1)
        desired = torch.cat([*desired, *[torch.ones_like(f) for f in flags]], dim=1)
        return achieved[0].cpu().numpy(), desired[0].cpu().numpy()

    def _goal_obs(self, raw_obs: dict, info: dict) -> dict:
        u = self.env.unwrapped
        drop = set(u.GOAL_OBS_KEYS)
        extra = {k: v for k, v in raw_obs["extra"].items() if k not in drop}
        if self.fine_scale:
            for k in FINE_OBS_KEYS:
                if k in extra:
                    extra[f"{k}_fine"] = torch.tanh(extra[k] * (u.workspace_half_size / self.fine_scale))
        if self.obstacle_scale:
            extra["obstacle_offset_fine"] = torch.tanh(u.obstacle_offsets() / self.obstacle_scale).reshape(u.num_envs, -1)
        state = {"agent": raw_obs["agent"], "extra": extra}
        observation = flatten_state_dict(state, use_torch=True)[0].to(torch.float32).cpu().numpy()
        achieved, desired = self.goals(info)
        return dict(observation=observation, achieved_goal=achieved, desired_goal=desired)

    def observation_from_env(self) -> dict:
        """The goal-dict observation of the env's current simulator state (e.g. after
        set_state_dict), as reset/step would return it."""
        u = self.env.unwrapped
        info = u.get_info()
        return self._goal_obs(u.get_obs(info), info)

    def reset(self, *, seed=None, options=None):
        raw, info = self.env.reset(seed=seed, options=options)
        full = self.env.unwrapped.get_info()
        return self._goal_obs(raw, full), _unbatch_info({**full, **info})

    def step(self, action):
        raw, reward, terminated, truncated, info = self.env.step(action)
        obs = self._goal_obs(raw, info)
        term, trunc = self._flags(terminated, truncated, info)
        if self.own_reward:
            reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"])
        return obs, float(_scalar(reward)), term, trunc, _unbatch_info(info)

    @property
    def reward_min(self) -> float:
        """The lowest step reward: -1, less the penalties (collision, other post)."""
        return -1.0 - self.collision_penalty - self.other_post_penalty

    def compute_reward(self, achieved_goal, desired_goal, info=None) -> np.ndarray:
        """Sparse reward (0 success, -1 otherwise, less collision_penalty where the achieved goal
        has collided and other_post_penalty where it holds the rail by another post) of goals
        (..., D); vectorised over leading dims, reads nothing but the goals."""
        achieved = torch.as_tensor(np.asarray(achieved_goal, dtype=np.float32))
        desired = torch.as_tensor(np.asarray(desired_goal, dtype=np.float32))
        if achieved.shape != desired.shape or achieved.shape[-1] != self.goal_dim:
            raise ValueError(f"goals must both have shape (..., {self.goal_dim}); "
                             f"got {tuple(achieved.shape)} and {tuple(desired.shape)}")
        # The same float32 operations as the tasks' evaluate(): ||goal - achieved||, the angle.
        dist = torch.linalg.norm(desired[..., :3] - achieved[..., :3], dim=-1)
        ok = dist < self.distance_threshold
        if self.direction_tolerance_deg is not None:
            ok = ok & (angle_between_deg(achieved[..., 3:6], desired[..., 3:6]) <= self.direction_tolerance_deg)
        if self.condition_names:
            f = self.flags_from
            ok = ok & (achieved[..., f:] >= desired[..., f:]).all(dim=-1)
        reward = ok.to(torch.float32) - 1.0
        if self._collision_flag is not None:
            reward = reward - self.collision_penalty * (achieved[..., self._collision_flag] < 0.5).to(torch.float32)
        if self._other_post_flag is not None:
            reward = reward - self.other_post_penalty * (achieved[..., self._other_post_flag] < 0.5).to(torch.float32)
        return reward.numpy()

    def goal_distance(self, achieved_goal, desired_goal) -> np.ndarray:
        """Distance (m) between the goal points, the conditions left out."""
        a, d = np.asarray(achieved_goal), np.asarray(desired_goal)
        return np.linalg.norm(d[..., :3] - a[..., :3], axis=-1)


class DemoStateResets(gym.Wrapper):
    """Training-time resets into demonstration states (Nair et al. 2018): each reset, with
    probability `prob`, the episode starts from the state of a random step of a random demo
    (the whole env state: robot, rail, goal and grasp), so long tasks are explored from their
    later stages too. The demo's control mode does not matter (states only). Wraps a
    GoalEnvWrapper or a state FlatEnv, directly or through action wrappers (which leave the
    observations alone); never use it for evaluation."""

    def __init__(self, env: gym.Env, path, prob: float, seed: Optional[int] = None):
        super().__init__(env)
        _check_probability("demo reset probability", prob)
        self.observed = below_action_wrappers(env)  # the wrapper whose observations the episodes see
        if not isinstance(self.observed, (GoalEnvWrapper, FlatEnv)) or env.unwrapped.obs_mode not in ("state", "state_dict"):
            raise TypeError("DemoStateResets wraps a state or goal env from rlman_ms.learning.make_env")
        u = env.unwrapped
        traj = load_trajectories(path, env_id=u.spec.id if u.spec else None)
        try:
            self.states = []  # one nested dict of (T + 1, ...) arrays per demo
            for i in range(len(traj)):
                self.states.append(traj.episode(i, need_env_states=True)["env_states"])
        finally:
            traj.close()
        self.lengths = np.array([_state_len(st) for st in self.states])
        self.prob = float(prob)
        self.rng = np.random.default_rng(seed)
        self.from_demo = False  # this episode started from a demo state
        self.start: Optional[tuple[int, int]] = None  # its (demo, step); None: a task start

    def reset(self, *, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            self.rng = np.random.default_rng([int(seed), 7919])
        prob = self.start_probability()
        self.from_demo = prob > 0 and self.rng.random() < prob
        self.start = self.pick_start() if self.from_demo else None
        if self.from_demo:
            obs, info = self.start_from(*self.start)
        return obs, info

    def start_probability(self) -> float:
        """The chance that the next episode starts from a demo state."""
        return self.prob

    def pick_start(self) -> tuple[int, int]:
        """(demo, step) of a demo-state start: a random step of a random demo."""
        i = int(self.rng.integers(len(self.states)))
        return i, int(self.rng.integers(self.lengths[i] - 1))  # not the last state: something is left to do

    def start_from(self, i: int, t: int) -> tuple:
        """Set the env to step t of demo i; (observation, info) as reset returns them."""
        u = self.env.unwrapped
        u.set_state_dict(index_state(self.states[i], t))
        if isinstance(self.observed, GoalEnvWrapper):
            obs = self.observed.observation_from_env()
        else:
            obs = _scalar(u.get_obs(u.get_info()))
        return obs, _unbatch_info(u.get_info())


class ReverseCurriculumResets(DemoStateResets):
    """A reverse curriculum over demo states, after RFCL (Tao et al., ICLR 2024), with one start
    offset shared by all demos. With probability `prob` an episode starts `back` steps before the
    end of a random demo (a step drawn in [end - back, end - back + step), at least 0) and lasts
    `back + hold` steps (truncated, not terminal; never more than the task's limit): long enough
    to redo the demo's last `back` steps and then hold the goal. It counts as a success when the
    goal is met at any of its steps: the training policy explores with noise that can knock a
    placed rail off its 3 mm goal again, and what the curriculum asks is whether the policy gets
    there from that start (holding it is what the sparse reward teaches); with `judge="end"` it
    counts only when the goal is still met at its last step, as the tests judge. Once `window` such
    episodes have ended and at least `threshold` of them succeeded, `back` grows by `step` and the
    count starts again, so the starts move from the demos' ends towards their initial states as
    the policy learns; the other episodes start from the task's own initial states. Once the
    starts are the demos' initial states (`done`), `final_prob` (if given) replaces `prob`: RFCL's
    forward stage, which trains on the task's own initial states rather than the few the demos
    began from. `curriculum_state()` / `load_curriculum_state()` save and restore the curriculum
    with a run's checkpoint."""

    JUDGES = ("once", "end")

    def __init__(self, env: gym.Env, path, prob: float, *, step: int = 5, window: int = 20, threshold: float = 0.6,
                 hold: int = 50, judge: str = "once", final_prob: Optional[float] = None, seed: Optional[int] = None):
        super().__init__(env, path, prob, seed)
        if judge not in self.JUDGES:
            raise ValueError(f"unknown curriculum judge {judge!r}; expected one of {self.JUDGES}")
        if final_prob is not None:
            _check_probability("curriculum final probability", final_prob)
        self.judge, self.final_prob = judge, final_prob
        for name, v in (("step", step), ("window", window), ("hold", hold)):
            if int(v) != v or v < 1:
                raise ValueError(f"curriculum {name} must be a whole number >= 1, got {v}")
        if not 0.0 < threshold <= 1.0:
            raise ValueError(f"curriculum threshold must lie in (0, 1], got {threshold}")
        self.step_size, self.window, self.threshold, self.hold = int(step), int(window), float(threshold), int(hold)
        self.limit = int(env.spec.max_episode_steps) if env.spec and env.spec.max_episode_steps else None
        self.back = self.step_size
        self.outcomes: list[bool] = []
        self.horizon: Optional[int] = None  # steps left in a curriculum episode; None: a task episode
        self.reached = False  # the goal was met in this curriculum episode

    @property
    def done(self) -> bool:
        """Every demo's curriculum start is its initial state."""
        return self.back >= int(self.lengths.max())

    def pick_start(self) -> tuple[int, int]:
        i = int(self.rng.integers(len(self.states)))
        last = int(self.lengths[i]) - 1  # index of the demo's final state
        t = max(0, last - self.back + int(self.rng.integers(self.step_size)))
        return i, min(t, last - 1)

    def start_probability(self) -> float:
        return self.final_prob if self.done and self.final_prob is not None else self.prob

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed, options=options)
        self.reached = False
        self.horizon = None
        if self.from_demo:
            self.horizon = self.back + self.hold if self.limit is None else min(self.back + self.hold, self.limit)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.horizon is not None:
            self.horizon -= 1
            success = bool(info.get("success", False))
            self.reached = self.reached or success
            truncated = truncated or self.horizon <= 0
            if terminated or truncated:
                self.record(self.reached if self.judge == "once" else success)
                self.horizon = None
        return obs, reward, terminated, truncated, info

    def record(self, success: bool) -> None:
        """One finished curriculum episode; moves the starts back once a window has succeeded."""
        self.outcomes.append(success)
        if len(self.outcomes) >= self.window:
            if np.mean(self.outcomes) >= self.threshold and not self.done:
                self.back += self.step_size
            self.outcomes = []

    def curriculum_state(self) -> dict:
        return dict(back=self.back, outcomes=list(self.outcomes), done=self.done)

    def load_curriculum_state(self, state: dict) -> None:
        self.back, self.outcomes = int(state["back"]), [bool(x) for x in state["outcomes"]]


def _check_probability(name: str, value: float) -> None:
    if not 0.0 <= value <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value}")


def _state_len(states) -> int:
    while isinstance(states, dict):
        states = next(iter(states.values()))
    return int(states.shape[0])


def make_env(env_id: str, kind: str = "state", *, seed: Optional[int] = None, ignore_terminations: bool = False,
             render_mode: Optional[str] = None, image_size: int = 64, fine_scale: Optional[float] = FINE_SCALE,
             fail_ends_episode: bool = False, reward_threshold: Optional[float] = None, collision_penalty: float = 0.0,
             obstacle_scale: Optional[float] = None, shield_margin: Optional[float] = None, shield_climb: bool = False,
             other_post_flag: bool = False, other_post_penalty: float = 0.0, **env_kwargs) -> gym.Env:
    """One env for SB3 (see the module doc). env_kwargs go to gym.make: control_mode,
    reward_mode, randomization, volume, grasp_mode, ... fine_scale, reward_threshold, collision_penalty,
    obstacle_scale, other_post_flag, other_post_penalty: GoalEnvWrapper's;
    fail_ends_episode: with ignore_terminations, a fail still ends the episode (_SingleEnv._flags);
    shield_margin (metres; the obstacles task in pd_ee_delta_pos): every action passes through
    rlman_ms.wrappers.ObstacleShieldWrapper, which keeps the tool and a rail it holds or pushes
    that far from the obstacles; shield_climb: a push against an obstacle's side rises over it."""
    if kind not in KINDS:
        raise ValueError(f"unknown env kind {kind!r}; expected one of {KINDS}")
    if reward_threshold is not None and kind != "goal":  # refused before an env is built
        raise ValueError(f"reward_threshold is a goal env's (kind='goal'), not kind={kind!r}'s")
    if collision_penalty and kind != "goal":
        raise ValueError(f"collision_penalty is a goal env's (kind='goal'), not kind={kind!r}'s")
    if obstacle_scale is not None and kind != "goal":
        raise ValueError(f"obstacle_scale is a goal env's (kind='goal'), not kind={kind!r}'s")
    if (other_post_flag or other_post_penalty) and kind != "goal":
        raise ValueError(f"other_post_flag and other_post_penalty are a goal env's (kind='goal'), not kind={kind!r}'s")
    if shield_climb and shield_margin is None:
        raise ValueError("shield_climb is the safety layer's: give shield_margin too")
    for key in ("obs_mode", "num_envs", "sim_backend"):
        if key in env_kwargs and env_kwargs[key] is not None:
            raise ValueError(f"make_env sets {key} itself (kind={kind!r}); do not pass it")
        env_kwargs.pop(key, None)
    obs_mode = dict(state="state", goal="state_dict", image="rgb")[kind]
    if kind != "image" and render_mode is None:
        env_kwargs.setdefault("render_backend", "none")  # no Vulkan device needed for state-only work
    env = gym.make(env_id, obs_mode=obs_mode, num_envs=1, sim_backend="physx_cpu", render_mode=render_mode, **env_kwargs)
    if shield_margin is not None:
        env = ObstacleShieldWrapper(env, shield_margin, climb=shield_climb)
    if kind == "goal":
        env = GoalEnvWrapper(env, ignore_terminations, fine_scale, fail_ends_episode, reward_threshold, collision_penalty,
                             obstacle_scale, other_post_flag, other_post_penalty)
    elif kind == "image":
        # one grey channel per sensor camera: the endoscope alone unless the task was made with more
        env = FlatEnv(EndoscopeGreyWrapper(env, size=image_size, camera=None), ignore_terminations, fail_ends_episode)
    else:
        env = FlatEnv(env, ignore_terminations, fail_ends_episode)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def make_vec_env(env_id: str, num_envs: int, kind: str = "state", *, seed: int = 0, start_method: str = "forkserver",
                 monitor: bool = True, wrap=None, **kwargs):
    """num_envs processes (SB3 SubprocVecEnv, forkserver: fork hangs once SAPIEN is loaded), or
    one in-process env (DummyVecEnv) for num_envs=1, each make_env(env_id, kind, **kwargs) with
    wrap(env) applied if given. Env i is seeded with seed + i."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    def build():
        env = make_env(env_id, kind, **kwargs)
        env = wrap(env) if wrap is not None else env
        return Monitor(env, info_keywords=("is_success",)) if monitor else env

    fns = [build] * num_envs
    venv = DummyVecEnv(fns) if num_envs == 1 else SubprocVecEnv(fns, start_method=start_method)
    venv.seed(seed)
    return venv
