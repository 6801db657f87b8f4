"""DDPG + HER on an rlman_ms task (goal observations, sparse reward), optionally with
demonstrations as in Nair et al. 2018: a second replay buffer of demo transitions (HER-relabelled
too), sampled beside the agent's own in every update, and a behaviour-cloning loss on the demo
samples, filtered by the critic (Q-filter: clone a demo action only where the critic rates it
above the policy's action).

    python baselines/ddpg_her.py --env-id RlmanReachRail-v1 --seed 0 --total-steps 50000
    python baselines/ddpg_her.py --env-id RlmanPickRail-v1 \\
        --demos demos/RlmanPickRail-v1/scripted/trajectory.h5 --total-steps 100000
    # long tasks: a quarter of the training episodes start from demo states
    python baselines/ddpg_her.py --env-id RlmanPickPlaceRail-v1 --randomization E1 \\
        --demos demos/RlmanPickPlaceRail-v1/scripted/trajectory.h5 --demo-reset-prob 0.25 --total-steps 100000

Demo files in another control mode (the shipped ones are pd_joint_pos) are converted into the
training control mode with ManiSkill's replay tool first (in <out>/demos/).
"""
from __future__ import annotations

import numpy as np
import torch as th
import torch.nn.functional as F

import common

from stable_baselines3 import TD3, HerReplayBuffer
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.utils import polyak_update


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

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        # HER's exploration: the noisy policy action, or with probability random_eps a uniform one
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if self.num_timesteps >= learning_starts and self.random_eps > 0:
            pick = np.random.random(n_envs) < self.random_eps
            if pick.any():
                uniform = np.random.uniform(-1, 1, buffer_action.shape).astype(buffer_action.dtype)
                buffer_action = np.where(pick[:, None], uniform, buffer_action)
                action = self.policy.unscale_action(buffer_action)
        return action, buffer_action

    @staticmethod
    def td_target(rewards, dones, next_q, gamma: float):
        """r + gamma Q', clipped to the returns a -1 / 0 reward allows, [-1 / (1 - gamma), 0].
        Training episodes end only at a fail (make_env(fail_ends_episode=True); time limits are not terminal):
        a terminal transition is an absorbing failure, worth the minimum whatever the goal."""
        q_min = -1.0 / (1.0 - gamma)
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
            target_q = self.td_target(rewards, dones, next_q, self.gamma)
        critic_loss = sum(F.mse_loss(q, target_q) for q in self.critic(obs, actions))
        self.critic.optimizer.zero_grad()
        critic_loss.backward()
        self.critic.optimizer.step()
        return critic_loss.item()

    def _update_targets(self) -> None:
        polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
        polyak_update(self.actor.parameters(), self.actor_target.parameters(), self.tau)

    def pretrain_on_demos(self, steps: int, progress: bool = True) -> None:
        """Before the first env step: fit the observation normaliser to the demo states, then
        train the actor by behaviour cloning on the demo transitions as recorded (no relabelled
        goals) and the critic on their TD targets (HER-relabelled), so RL starts from the
        demonstrator's policy and a critic that values it (on the kidney and obstacle tasks that
        head start was lost within the first epoch of RL: baselines/README.md)."""
        from tqdm import tqdm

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


def demo_buffer(path: str, run: common.Run, venv, n_sampled_goal: int) -> HerReplayBuffer:
    """A HER buffer holding the demonstrations, re-run in a goal env of the training settings."""
    from rlman_ms.demos import convert, load_goal_transitions, load_trajectories

    probe = run.make_one()
    mode = probe.unwrapped.control_mode
    traj = load_trajectories(path, env_id=run.args.env_id)
    file_mode = traj.control_mode
    traj.close()
    if file_mode != mode:
        path = convert(path, mode, out_dir=run.out / "demos")
    tr = load_goal_transitions(path, probe)
    probe.close()
    n = len(tr["action"])
    buf = HerReplayBuffer(n + 1, venv.observation_space, venv.action_space, env=venv, device="cpu", n_envs=1,
                          n_sampled_goal=n_sampled_goal, goal_selection_strategy="future")
    keys = ("observation", "achieved_goal", "desired_goal")
    for t in range(n):
        done = bool(tr["done"][t])
        buf.add({k: tr[k][t][None] for k in keys}, {k: tr[f"next_{k}"][t][None] for k in keys},
                tr["action"][t][None], np.array([tr["reward"][t]]), np.array([done]),
                [{"TimeLimit.truncated": done}])  # a demo's end is a cut, not a terminal state
    episodes = int(tr["done"].sum())
    print(f"demo buffer: {episodes} episodes, {n} transitions, {int(tr['success'][tr['done']].sum())} end in success")
    return buf


def main(argv=None):
    p = common.build_parser("ddpg_her", __doc__, total_steps=50_000, num_envs=1, reward_mode="sparse")
    p.add_argument("--td3", action="store_true", help="TD3 instead of DDPG: twin critics, delayed actor, target smoothing")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--demo-batch-size", type=int, default=128)
    p.add_argument("--bc-weight", type=float, default=1.0, help="weight of the BC loss against -Q (with --demos; Q-filtered unless --no-q-filter)")
    p.add_argument("--no-q-filter", action="store_true",
                   help="with --demos: clone every demo sample, not only those the critic rates above the policy's action")
    p.add_argument("--gamma", type=float, default=0.98)
    p.add_argument("--action-l2", type=float, default=1.0, help="L2 penalty on the actor's actions")
    p.add_argument("--random-eps", type=float, default=0.3, help="share of uniformly random exploration actions")
    p.add_argument("--noise", type=float, default=0.2, help="std of the Gaussian exploration noise")
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--demo-reset-prob", type=float, default=0.0,
                   help="with --demos: share of training episodes that start from a random demo state (Nair et al. 2018)")
    p.add_argument("--fail-ends-episode", action="store_true",
                   help="end training episodes at the first fail (a collision, the rail off the table), valued as an absorbing failure")
    p.add_argument("--bc-pretrain-steps", type=int, default=0,
                   help="with --demos: behaviour-cloning updates of the actor (and TD updates of the critic) on the demos before the first env step")
    p.add_argument("--n-sampled-goal", type=int, default=4)
    p.add_argument("--train-freq", type=int, default=10, help="env steps between updates")
    p.add_argument("--gradient-steps", type=int, default=4, help="updates each time (0.4 per env step, as in HER)")
    args = p.parse_args(argv)
    args = common.finish_args(args, ("td3" if args.td3 else "ddpg") + ("_her_demos" if args.demos else "_her"))
    if args.num_envs != 1:
        raise SystemExit("ddpg_her.py trains one env in-process (--num-envs 1)")
    if args.demo_reset_prob and not args.demos:
        raise SystemExit("--demo-reset-prob needs --demos")
    if args.bc_pretrain_steps and not args.demos:
        raise SystemExit("--bc-pretrain-steps needs --demos")
    if args.no_q_filter and not args.demos:
        raise SystemExit("--no-q-filter needs --demos")
    from rlman_ms.learning import DemoStateResets

    reset_wrap = (lambda env: DemoStateResets(env, args.demos, args.demo_reset_prob)) if args.demo_reset_prob else None
    run = common.Run(args, "goal", off_policy=True, wrap_train_env=reset_wrap,
                     make_kwargs=dict(fail_ends_episode=True) if args.fail_ends_episode else None)

    def build(venv):
        n_act = venv.action_space.shape[0]
        twin = dict(policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5) if args.td3 else \
            dict(policy_delay=1, target_policy_noise=0.1, target_noise_clip=0.0)
        return DDPGDemo("MultiInputPolicy", venv, learning_rate=args.lr, batch_size=args.batch_size, buffer_size=args.total_steps,
                        learning_starts=args.learning_starts, gamma=args.gamma, tau=0.05,
                        train_freq=args.train_freq, gradient_steps=args.gradient_steps,
                        action_noise=NormalActionNoise(np.zeros(n_act), args.noise * np.ones(n_act)),
                        replay_buffer_class=HerReplayBuffer,
                        replay_buffer_kwargs=dict(n_sampled_goal=args.n_sampled_goal, goal_selection_strategy="future"),
                        policy_kwargs=run.goal_policy_kwargs(net_arch=[256, 256, 256], n_critics=2 if args.td3 else 1),
                        tensorboard_log=str(run.out / "tb"), seed=args.seed, device="cpu", verbose=0, **twin)

    def attach_demos(model, venv):
        model.action_l2, model.random_eps = args.action_l2, args.random_eps
        if args.demos:
            model.demo_buffer = demo_buffer(args.demos, run, venv, args.n_sampled_goal)
            model.demo_batch_size, model.bc_weight = args.demo_batch_size, args.bc_weight
            model.q_filter = not args.no_q_filter
            if args.bc_pretrain_steps and model.num_timesteps == 0:  # a fresh run, not a resumed one
                model.pretrain_on_demos(args.bc_pretrain_steps, progress=not args.no_progress)
                run.write_start_row(model, venv)

    return common.train(run, build, lambda path, venv: DDPGDemo.load(path, env=venv, device="cpu"), after_build=attach_demos)


if __name__ == "__main__":
    main()
