"""DDPG + HER (goal observations, sparse reward), optionally with demonstrations as in Nair et
al. 2018: a second replay buffer of demo transitions (HER-relabelled too), sampled beside the
agent's own in every update, and a behaviour-cloning loss on the demo samples, filtered by the
critic (Q-filter: clone a demo action only where the critic rates it above the policy's action).
With demo_reset_prob a share of the training episodes start from demo states: random ones, or
with demo_curriculum a reverse curriculum that starts them near the demos' ends and moves the
starts back as the policy succeeds from them (rlman_ms.learning.ReverseCurriculumResets), and
with curriculum_final_prob a forward stage on the task's own initial states once it is done.
td3: TD3 instead of DDPG (twin critics, delayed actor, target smoothing). critic_layer_norm:
LayerNorm after each of the critic's hidden layers (RLPD, Ball et al. 2023), which bounds the
critic's values on actions far from the data it was fitted on. collision_penalty: the obstacles'
training reward charges a colliding step 1 + collision_penalty (rlman_ms.learning.GoalEnvWrapper).
her_keep_conditions: HER relabels the goal's point (and direction) only, its conditions stay asked
(ConditionKeepingHerBuffer); her_keep_share: the share of the relabelled goals that keep them.
lr_final: the learning rate falls linearly from lr to it over the run (SB3's LinearSchedule of
the progress left), so the last updates move the policy less than the first. policy_average: the
tests (epoch, final, evaluate.py) act with a running average of the actor's weights, updated by
that rate after each actor update (Polyak averaging of the iterates), while training explores
with the actor itself (AveragedActorPolicy).

Demo files in another control mode (the shipped ones are pd_joint_pos) are converted into the
training control mode with ManiSkill's replay tool first (into <run>/demos/).
"""
from __future__ import annotations

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.policies import ContinuousCritic
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import create_mlp
from stable_baselines3.common.utils import LinearSchedule, polyak_update
from stable_baselines3.td3.policies import MultiInputPolicy
from torch import nn
from tqdm import tqdm

from baselines.config import BOOL, FLOAT, INT, NONE, STR, Param, non_negative, positive, probability, repo_path
from baselines.run import train as run_training
from baselines.wrappers import BinaryJawActions
from rlman_ms.demos import convert, load_goal_transitions, load_trajectories
from rlman_ms.learning import DemoStateResets, ReverseCurriculumResets

OFF_POLICY = True
STAGE_KEYS = ("collision_penalty", "fail_ends_episode", "reward_threshold")
"""Settings a --continue-from stage may change: they shape the training envs' reward and
episodes (configure_envs), made anew for the continued run, not the saved model."""
PARAMS = {
    "td3": Param(False, BOOL, "TD3 instead of DDPG: twin critics, delayed actor, target smoothing"),
    "critic_layer_norm": Param(False, BOOL, "LayerNorm after each hidden layer of the critic (RLPD)"),
    "lr": Param(1e-3, FLOAT, "learning rate", check=positive),
    "lr_final": Param(None, FLOAT + NONE, "the learning rate at total_steps, reached linearly from lr (actor and critic); "
                      "default: lr throughout", check=positive),
    "batch_size": Param(256, INT, "minibatch size (the agent's own transitions)", check=positive),
    "demo_batch_size": Param(128, INT, "demo transitions added to every minibatch", check=positive),
    "bc_weight": Param(1.0, FLOAT, "weight of the BC loss against -Q", check=non_negative),
    "q_filter": Param(True, BOOL, "clone a demo action only where the critic rates it above the policy's"),
    "gamma": Param(0.98, FLOAT, "discount", check=probability),
    "tau": Param(0.05, FLOAT, "target network update rate", check=probability),
    "action_l2": Param(1.0, FLOAT, "L2 penalty on the actor's actions", check=non_negative),
    "random_eps": Param(0.3, FLOAT, "share of uniformly random exploration actions", check=probability),
    "noise": Param(0.2, FLOAT, "std of the Gaussian exploration noise", check=non_negative),
    "learning_starts": Param(1000, INT, "random steps before the first update", check=non_negative),
    "demo_reset_prob": Param(0.0, FLOAT, "share of training episodes that start from a random demo state", check=probability),
    "demo_curriculum": Param(False, BOOL, "demo-state starts as a reverse curriculum (from the demos' ends backwards)"),
    "curriculum_step": Param(5, INT, "curriculum: steps the starts move back each time", check=positive),
    "curriculum_window": Param(20, INT, "curriculum: curriculum episodes judged before each move", check=positive),
    "curriculum_threshold": Param(0.6, FLOAT, "curriculum: success share of a window that moves the starts back",
                                  check=lambda v: None if 0.0 < v <= 1.0 else "must lie in (0, 1]"),
    "curriculum_hold": Param(50, INT, "curriculum: steps a curriculum episode lasts past its demo's end", check=positive),
    "curriculum_judge": Param("once", STR, "curriculum: an episode succeeds when the goal is met at any step (once) "
                              "or still at its last step (end, as the tests judge)", choices=ReverseCurriculumResets.JUDGES),
    "curriculum_final_prob": Param(None, FLOAT + NONE, "curriculum: share of demo-state starts once every start is a demo's "
                                   "initial state (the forward stage; default: demo_reset_prob)", check=probability),
    "fail_ends_episode": Param(False, BOOL, "end training episodes at the first fail, valued as an absorbing failure"),
    "reward_threshold": Param(None, FLOAT + NONE, "metres: the goal distance the training reward (and HER's relabelled "
                              "goals) counts as reached (default: the task's success radius); tests judge at the task's",
                              check=positive),
    "collision_penalty": Param(0.0, FLOAT, "training reward: extra cost of a step that collides (goal envs whose goal "
                               "conditions include no_collision: the obstacles); tests judge success only", check=non_negative),
    "other_post_penalty": Param(0.0, FLOAT, "training reward: extra cost of a step that holds the rail by a post other "
                                "than its grasp site (carry tasks); every env's goals then get the not_other_post "
                                "condition (rlman_ms.learning.GoalEnvWrapper); tests judge success only", check=non_negative),
    "binary_jaw": Param(False, BOOL, "the jaw action as a switch, in training and tests: below 0 closes fully, else opens (BinaryJawActions)"),
    "bc_pretrain_steps": Param(0, INT, "BC (actor) and TD (critic) updates on the demos before the first env step", check=non_negative),
    "n_sampled_goal": Param(4, INT, "HER: relabelled goals per transition", check=positive),
    "her_keep_conditions": Param(False, BOOL, "HER relabels the goal's point (and direction) only: a relabelled goal still "
                                 "asks the task's conditions (e.g. the rail held at its grasp site), not the future step's"),
    "her_keep_share": Param(1.0, FLOAT, "her_keep_conditions: the share of the relabelled goals that keep the conditions "
                            "(drawn per goal); the others copy the future step's, as plain HER", check=probability),
    "train_freq": Param(10, INT, "env steps between updates", check=positive),
    "gradient_steps": Param(4, INT, "updates each time (0.4 per env step, as in HER)", check=positive),
    "net_arch": Param([256, 256, 256], (list,), "actor and critic layers"),
    "policy_average": Param(None, FLOAT + NONE, "the rate of a running average of the actor's weights that the tests act "
                            "with (training explores with the actor); default: the tests act with the actor",
                            check=lambda v: None if 0.0 < v <= 1.0 else "must lie in (0, 1]"),
}


def kind(cfg) -> str:
    return "goal"


def check(cfg) -> list[str]:
    errors = []
    if cfg.num_envs != 1:
        errors.append("num_envs: ddpg_her trains one env in-process (1)")
    if cfg.obs_mode != "state":
        errors.append("obs_mode: ddpg_her trains on (goal) state observations")
    if cfg.demo_curriculum and not cfg.demo_reset_prob:
        errors.append("demo_curriculum: needs demo_reset_prob > 0 (the share of curriculum starts)")
    for key, default in (("curriculum_judge", "once"), ("curriculum_final_prob", None)):
        if getattr(cfg, key) != default and not cfg.demo_curriculum:
            errors.append(f"{key}: needs demo_curriculum")
    for key, default in (("demo_reset_prob", 0.0), ("bc_pretrain_steps", 0), ("q_filter", True)):
        if getattr(cfg, key) != default and not cfg.demos:
            errors.append(f"{key}: needs demos")
    if cfg.reward_mode != "sparse":
        errors.append("reward_mode: HER relabels the sparse reward")
    if cfg.her_keep_share != 1.0 and not cfg.her_keep_conditions:
        errors.append("her_keep_share: needs her_keep_conditions")
    return errors


def wrap_env(cfg):
    return BinaryJawActions if cfg.binary_jaw else None


def goal_env_kwargs(cfg) -> dict:
    """make_env settings of every env of the run, the tests' too: they shape the goals the policy reads."""
    return dict(other_post_flag=True) if cfg.other_post_penalty else {}


class LayerNormCritic(ContinuousCritic):
    """SB3's critic with a LayerNorm between each hidden layer's Linear and its activation. With
    layer-normalised features the output is bounded by the network's weights whatever the input,
    so the critic cannot extrapolate to large values on actions far from its data, which the actor
    would then chase; RLPD (Ball et al., ICML 2023) found it what keeps the values in check when
    off-policy RL learns beside offline data."""

    def __init__(self, **kwargs):  # TD3Policy.make_critic passes every argument by name
        super().__init__(**kwargs)
        in_dim = kwargs["features_dim"] + get_action_dim(self.action_space)
        for idx in range(self.n_critics):
            q_net = nn.Sequential(*create_mlp(in_dim, 1, kwargs["net_arch"], kwargs.get("activation_fn", nn.ReLU),
                                              post_linear_modules=[nn.LayerNorm]))
            self.add_module(f"qf{idx}", q_net)  # replaces the parent's module of the same name
            self.q_networks[idx] = q_net


class LayerNormCriticPolicy(MultiInputPolicy):
    """TD3's policy for dict (goal) observations, with LayerNormCritic as its critic."""

    def make_critic(self, features_extractor=None) -> ContinuousCritic:
        kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        return LayerNormCritic(**kwargs).to(self.device)


class AveragedActor:
    """A TD3 policy mixin with a third actor, actor_avg: a running average of the actor's weights
    (DDPGDemo moves it after every actor update). predict() acts with it, so the tests and saved
    models judge the average, except while act_with_average is off (DDPGDemo's exploration). The
    epoch tests of the obstacle task swing by 0.1-0.2 between neighbouring epochs; an average over
    about 1 / rate updates smooths the iterates the tests would otherwise sample."""

    act_with_average = True

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.actor_avg = self.make_actor(features_extractor=None)
        self.actor_avg.load_state_dict(self.actor.state_dict())
        self.actor_avg.set_training_mode(False)
        self.actor_avg.requires_grad_(False)

    def _predict(self, observation, deterministic: bool = False):
        return (self.actor_avg if self.act_with_average else self.actor)(observation)


class AveragedActorPolicy(AveragedActor, MultiInputPolicy):
    """TD3's policy for dict (goal) observations with an averaged actor for the tests."""


class AveragedActorLayerNormCriticPolicy(AveragedActor, LayerNormCriticPolicy):
    """LayerNormCriticPolicy with an averaged actor for the tests."""


class DDPGDemo(TD3):
    """DDPG (TD3's machinery with one critic, no policy delay, no target smoothing; or TD3 with
    --td3) as HER's authors run it (Andrychowicz et al. 2017): target Q clipped to the range a
    -1/step reward allows, and an L2 penalty on the actor's actions (without it the actor
    saturates at the box corners); with a demo buffer, its samples join every batch and a
    Q-filtered BC loss pulls the actor towards the demo actions (Nair et al. 2018)."""

    demo_buffer = None
    demo_batch_size = 128
    bc_weight = 1.0
    q_filter = True
    """False: clone every demo sample. Where the critic overrates the actor's own actions (the
    kidney: it kept 1-2 % of the demo samples, so BC was off) the filter silences the demos."""
    action_l2 = 1.0
    random_eps = 0.3

    policy_average = None
    """The rate of the tests' running average of the actor (AveragedActorPolicy), or None."""

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        # HER's exploration: the noisy policy action, or with probability random_eps a uniform one;
        # from the actor itself where the tests act with its average
        averaged = isinstance(self.policy, AveragedActor)
        if averaged:
            self.policy.act_with_average = False
        try:
            action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        finally:
            if averaged:
                self.policy.act_with_average = True
        if self.num_timesteps >= learning_starts and self.random_eps > 0:
            pick = np.random.random(n_envs) < self.random_eps
            if pick.any():
                uniform = np.random.uniform(-1, 1, buffer_action.shape).astype(buffer_action.dtype)
                buffer_action = np.where(pick[:, None], uniform, buffer_action)
                action = self.policy.unscale_action(buffer_action)
        return action, buffer_action

    reward_min = -1.0
    """The lowest step reward (-(1 + collision_penalty) with a collision penalty): sets the clip."""

    @staticmethod
    def td_target(rewards, dones, next_q, gamma: float, reward_min: float = -1.0):
        """r + gamma Q', clipped to the returns a reward_min / 0 reward allows, [reward_min / (1 - gamma), 0].
        Training episodes end only at a fail (make_env(fail_ends_episode=True); time limits are not terminal):
        a terminal transition is an absorbing failure, worth the minimum whatever the goal."""
        q_min = reward_min / (1.0 - gamma)
        return th.where(dones > 0, th.full_like(rewards, q_min), rewards + gamma * next_q).clamp(q_min, 0.0)

    @staticmethod
    def bc_weights(q_demo, q_pi, q_filter: bool = True):
        """(weight, passed) per demo sample of the BC loss: passed = 1 where the critic rates the
        demo action above the policy's (Nair et al.'s Q-filter); weight = passed, or 1 for every
        sample without the filter."""
        passed = (q_demo > q_pi).float()
        return (passed if q_filter else th.ones_like(passed)), passed

    def _critic_step(self, obs, next_obs, actions, rewards, dones) -> float:
        """One critic update towards the clipped TD target of the target networks; its loss."""
        with th.no_grad():
            next_actions = self.actor_target(next_obs)
            if self.target_noise_clip > 0:  # TD3's target policy smoothing
                noise = (th.randn_like(next_actions) * self.target_policy_noise).clamp(-self.target_noise_clip, self.target_noise_clip)
                next_actions = (next_actions + noise).clamp(-1, 1)
            next_q = th.cat(self.critic_target(next_obs, next_actions), dim=1).min(dim=1, keepdim=True)[0]
            target_q = self.td_target(rewards, dones, next_q, self.gamma, self.reward_min)
        critic_loss = sum(F.mse_loss(q, target_q) for q in self.critic(obs, actions))
        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self.critic.optimizer.step()
        return critic_loss.item()

    def _update_targets(self) -> None:
        """After each actor update: the target networks, and the tests' average of the actor."""
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)
        if self.policy_average is not None:
            polyak_update(self.actor.parameters(), self.policy.actor_avg.parameters(), self.policy_average)

    def pretrain_on_demos(self, steps: int, progress: bool = True) -> None:
        """Before the first env step: fit the observation normaliser to the demo states, then
        train the actor by behaviour cloning on the demo transitions as recorded (no relabelled
        goals) and the critic on their TD targets (HER-relabelled), so RL starts from the
        demonstrator's policy and a critic that values it. After 5000 such updates the kidney
        policy met the goal at some step in 3 of 20 test episodes, and in none after the first
        epoch of RL; the obstacle policy met it in none (results/archive/attempts/*_bcpretrain5k_seed0)."""
        buf, norm = self.demo_buffer, self._vec_normalize_env
        if norm is not None and norm.norm_obs:  # goal observations: a normaliser per normalised key
            for key, rms in norm.obs_rms.items():
                rms.update(buf.observations[key][:buf.pos].reshape(buf.pos, -1))
        self.policy.set_training_mode(True)
        her_ratio, first_bc_loss = buf.her_ratio, None
        for _ in tqdm(range(steps), desc="BC pretraining", disable=not progress, mininterval=5):
            demo = buf.sample(self.batch_size, env=norm)
            critic_loss = self._critic_step(demo.observations, demo.next_observations, demo.actions, demo.rewards, demo.dones)
            buf.her_ratio = 0.0  # clone each action for the goal it was recorded with
            real = buf.sample(self.batch_size, env=norm)
            buf.her_ratio = her_ratio
            bc_loss = ((self.actor(real.observations) - real.actions) ** 2).sum(dim=1).mean()
            self.actor.optimizer.zero_grad()
            bc_loss.backward()
            self.actor.optimizer.step()
            self._update_targets()
            first_bc_loss = bc_loss.item() if first_bc_loss is None else first_bc_loss
        print(f"BC pretraining: {steps} updates, BC loss {first_bc_loss:.4f} -> {bc_loss.item():.4f}, critic loss {critic_loss:.4f}")

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer, self.critic.optimizer])
        actor_losses, critic_losses, bc_losses, kept = [], [], [], []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            obs, next_obs, actions = batch.observations, batch.next_observations, batch.actions
            rewards, dones = batch.rewards, batch.dones
            n_demo = 0
            if self.demo_buffer is not None:
                demo = self.demo_buffer.sample(self.demo_batch_size, env=self._vec_normalize_env)
                n_demo = demo.actions.shape[0]
                obs = {k: th.cat([v, demo.observations[k]]) for k, v in obs.items()}
                next_obs = {k: th.cat([v, demo.next_observations[k]]) for k, v in next_obs.items()}
                actions, rewards, dones = th.cat([actions, demo.actions]), th.cat([rewards, demo.rewards]), th.cat([dones, demo.dones])
            critic_losses.append(self._critic_step(obs, next_obs, actions, rewards, dones))

            if self._n_updates % self.policy_delay == 0:
                pi = self.actor(obs)
                q_pi = self.critic.q1_forward(obs, pi)
                actor_loss = -q_pi.mean() + self.action_l2 * (pi ** 2).mean()
                if n_demo:
                    with th.no_grad():
                        demo_obs = {k: v[-n_demo:] for k, v in obs.items()}
                        weight, passed = self.bc_weights(self.critic.q1_forward(demo_obs, actions[-n_demo:]),
                                                         q_pi[-n_demo:], self.q_filter)
                    bc_loss = (((pi[-n_demo:] - actions[-n_demo:]) ** 2).sum(dim=1, keepdim=True) * weight).mean()
                    actor_loss = actor_loss + self.bc_weight * bc_loss
                    bc_losses.append(bc_loss.item())
                    kept.append(passed.mean().item())  # the filter's verdict, logged with or without it
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
                self._update_targets()
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", np.mean(critic_losses))
        if actor_losses:
            self.logger.record("train/actor_loss", np.mean(actor_losses))
        if bc_losses:
            self.logger.record("train/bc_loss", np.mean(bc_losses))
            self.logger.record("train/q_filter_pass", np.mean(kept))


class ConditionKeepingHerBuffer(HerReplayBuffer):
    """HER ("future") that relabels the desired goal's point (and direction) only: the goal's
    conditions (rlman_ms.learning: the flags from index flags_from on) stay 1, as every task
    goal asks them, so a relabelled goal counts as met only where they hold too. Plain HER copies
    the future step's flags, so a rail carried by another post than its grasp site meets the goals
    it relabels (grasped_at_site 0 asked, 0 achieved), which the tests never count.

    keep_share < 1 keeps the conditions in that share of the relabelled goals only (drawn per
    goal from numpy's global generator, which SB3 seeds and samples its own goals from); the
    rest copy the future step's flags. The critic then sees the same carried rail rewarded where
    the goal copies its flags and not where the goal asks them, so the asked flags decide, while
    the goals that copy them still reward the carry as plain HER does."""

    def __init__(self, *args, flags_from: int, keep_share: float = 1.0, **kwargs):
        super().__init__(*args, **kwargs)
        if not 0.0 <= keep_share <= 1.0:
            raise ValueError(f"keep_share must lie in [0, 1], got {keep_share}")
        self.flags_from = int(flags_from)
        self.keep_share = float(keep_share)

    def _sample_goals(self, batch_indices: np.ndarray, env_indices: np.ndarray) -> np.ndarray:
        goals = super()._sample_goals(batch_indices, env_indices).copy()
        if self.keep_share >= 1.0:  # no draw: a run keeping every goal's conditions samples as before the share
            goals[..., self.flags_from:] = 1.0
        else:
            keep = np.random.random_sample(goals.shape[:-1]) < self.keep_share
            goals[keep, self.flags_from:] = 1.0
        return goals


def her_buffer(cfg, venv) -> tuple[type, dict]:
    """The replay buffer class and its kwargs (past SB3's own) for the run's HER."""
    kwargs = dict(n_sampled_goal=cfg.n_sampled_goal, goal_selection_strategy="future")
    if cfg.her_keep_conditions:
        return ConditionKeepingHerBuffer, dict(kwargs, flags_from=venv.get_attr("flags_from")[0],
                                               keep_share=cfg.her_keep_share)
    return HerReplayBuffer, kwargs


def load(path, venv, cfg):
    return DDPGDemo.load(path, env=venv, device="cpu")


def demo_buffer(path, run, venv, n_sampled_goal: int) -> HerReplayBuffer:
    """A HER buffer holding the demonstrations, re-run in a goal env of the training settings."""
    probe = run.make_one(**run.train_make_kwargs)  # the demo rewards as the training envs give them
    mode = probe.unwrapped.control_mode
    with load_trajectories(path, env_id=run.cfg.env_id) as traj:
        file_mode = traj.control_mode
    if file_mode != mode:
        path = convert(path, mode, out_dir=run.out / "demos")
    tr = load_goal_transitions(path, probe)
    probe.close()
    n = len(tr["action"])
    buffer_class, kwargs = her_buffer(run.cfg, venv)
    buf = buffer_class(n + 1, venv.observation_space, venv.action_space, env=venv, device="cpu", n_envs=1,
                       **dict(kwargs, n_sampled_goal=n_sampled_goal))
    keys = ("observation", "achieved_goal", "desired_goal")
    for t in range(n):
        done = bool(tr["done"][t])
        buf.add({k: tr[k][t][None] for k in keys}, {k: tr[f"next_{k}"][t][None] for k in keys},
                tr["action"][t][None], np.array([tr["reward"][t]]), np.array([done]),
                [{"TimeLimit.truncated": done}])  # a demo's end is a cut, not a terminal state
    episodes = int(tr["done"].sum())
    print(f"demo buffer: {episodes} episodes, {n} transitions, {int(tr['success'][tr['done']].sum())} end in success")
    return buf


def configure_envs(run) -> None:
    """The run's env settings: demo-state starts and a tighter reward radius for the training
    envs, fails ending episodes in all of them."""
    cfg = run.cfg
    demos = repo_path(cfg.demos)
    if cfg.demo_curriculum:
        run.wrap_train_env = lambda env: ReverseCurriculumResets(
            env, demos, cfg.demo_reset_prob, step=cfg.curriculum_step, window=cfg.curriculum_window,
            threshold=cfg.curriculum_threshold, hold=cfg.curriculum_hold, judge=cfg.curriculum_judge,
            final_prob=cfg.curriculum_final_prob)
    elif cfg.demo_reset_prob:
        run.wrap_train_env = lambda env: DemoStateResets(env, demos, cfg.demo_reset_prob)
    if cfg.fail_ends_episode:
        run.make_kwargs = dict(fail_ends_episode=True)
    if cfg.reward_threshold is not None:  # the training envs and the demo buffer; tests keep the task's
        run.train_make_kwargs["reward_threshold"] = cfg.reward_threshold
    if cfg.collision_penalty:
        run.train_make_kwargs["collision_penalty"] = cfg.collision_penalty
    if cfg.other_post_penalty:
        run.train_make_kwargs["other_post_penalty"] = cfg.other_post_penalty


def train(run) -> dict:
    cfg = run.cfg
    demos = repo_path(cfg.demos)
    configure_envs(run)

    def build(venv):
        n_act = venv.action_space.shape[0]
        twin = dict(policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5) if cfg.td3 else \
            dict(policy_delay=1, target_policy_noise=0.1, target_noise_clip=0.0)
        policy = LayerNormCriticPolicy if cfg.critic_layer_norm else "MultiInputPolicy"
        if cfg.policy_average is not None:
            policy = AveragedActorLayerNormCriticPolicy if cfg.critic_layer_norm else AveragedActorPolicy
        buffer_class, buffer_kwargs = her_buffer(cfg, venv)
        learning_rate = cfg.lr if cfg.lr_final is None else LinearSchedule(cfg.lr, cfg.lr_final, 1.0)
        return DDPGDemo(policy, venv, learning_rate=learning_rate, batch_size=cfg.batch_size, buffer_size=cfg.total_steps,
                        learning_starts=cfg.learning_starts, gamma=cfg.gamma, tau=cfg.tau,
                        train_freq=cfg.train_freq, gradient_steps=cfg.gradient_steps,
                        action_noise=NormalActionNoise(np.zeros(n_act), cfg.noise * np.ones(n_act)),
                        replay_buffer_class=buffer_class, replay_buffer_kwargs=buffer_kwargs,
                        policy_kwargs=run.goal_policy_kwargs(net_arch=list(cfg.net_arch), n_critics=2 if cfg.td3 else 1),
                        tensorboard_log=str(run.out / "tb"), seed=cfg.seed, device="cpu", verbose=0, **twin)

    def attach_demos(model, venv):
        model.action_l2, model.random_eps = cfg.action_l2, cfg.random_eps
        model.policy_average = cfg.policy_average
        model.reward_min = venv.get_attr("reward_min")[0]  # the training envs' lowest step reward
        if demos is not None:
            model.demo_buffer = demo_buffer(demos, run, venv, cfg.n_sampled_goal)
            model.demo_batch_size, model.bc_weight, model.q_filter = cfg.demo_batch_size, cfg.bc_weight, cfg.q_filter
            if cfg.bc_pretrain_steps and model.num_timesteps == 0:  # a fresh run, not a resumed one
                model.pretrain_on_demos(cfg.bc_pretrain_steps, progress=run.progress_bar)
                run.write_start_row(model, venv)

    return run_training(run, build, after_build=attach_demos, learning_starts=cfg.learning_starts)
