"""DAgger (Ross et al. 2011) on an rlman_ms task, with the task's scripted expert as the
labeller: the policy (the same goal-conditioned actor as ddpg_her.py's) is trained by regression
onto the expert's action at every state it visits, so it learns to recover from its own
mistakes rather than only to copy the demonstrated trajectories (which is where behaviour
cloning from demos falls off on the kidney: baselines/README.md).

The experts (rlman_ms.experts) compute their action from the env's current state, so they can
label any state, including ones no demo passes through. Each step the executed action is the
expert's with probability beta and the policy's otherwise; beta = beta_decay ** epoch, so the
first epoch (50 training episodes) is the expert alone, and later epochs are more and more the
policy's own. Every visited state goes into the aggregated data set with the expert's label.

    python baselines/dagger.py --env-id RlmanRetrieveRailKidney-v1 --seed 0 --total-steps 60000
    python baselines/dagger.py --env-id RlmanPickPlaceRailObstacles-v1 --seed 0 --total-steps 50000

With --obs-mode image the policy sees only the task's grey camera frames (a CNN actor; with
--views two_views on RlmanReachTarget-v1 two channels) while the expert still labels from the
state: it tells whether a frame holds what the action needs, apart from how an RL algorithm
finds that action.

    python baselines/dagger.py --env-id RlmanReachTarget-v1 --obs-mode image --views two_views --seed 0

An imitation learner, not a reinforcement learner: it needs the expert at training time (not at
test time: the epoch and final tests run the policy alone). It shares ddpg_her.py's outputs,
--resume and checkpoints (the aggregated data set is the checkpoint's replay buffer).
"""
from __future__ import annotations

import numpy as np
import torch as th

import common

from stable_baselines3 import TD3


def inner_env(venv):
    """The single in-process env under the VecEnv wrappers (DummyVecEnv with one env)."""
    v = venv
    while not hasattr(v, "envs"):
        v = v.venv
    if len(v.envs) != 1:
        raise ValueError("DAgger labels one in-process env (--num-envs 1)")
    return v.envs[0]


class DAgger(TD3):
    """TD3's actor (and SB3's off-policy loop, replay buffer and checkpoints) trained by DAgger:
    `_sample_action` executes the expert's or the policy's action and hands the expert's label to
    the buffer in place of the executed action; `train` regresses the actor onto those labels.
    The critic is built but never trained or used."""

    expert = None
    beta_decay = 0.5
    epoch_episodes = 50

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["expert"]  # re-attached from --env-id on load

    def beta(self) -> float:
        """The share of expert-executed steps in the current epoch."""
        return float(self.beta_decay ** (self._episode_num // self.epoch_episodes))

    def expert_action(self) -> np.ndarray:
        """The expert's action at the env's current state (the state of self._last_obs), (1, A)."""
        if self.expert is None:
            raise RuntimeError("DAgger trains with its labeller: set model.expert = rlman_ms.experts.make_expert(env_id, labeller=True)")
        env = inner_env(self.env)
        return self.expert(env).detach().cpu().numpy().astype(np.float32).reshape(1, -1)

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        label = self.expert_action()
        if np.random.random() < self.beta():
            action = label
        else:
            action, _ = self.predict(self._last_obs, deterministic=True)
        # the buffer stores the label: what the expert would have done here
        return action, self.policy.scale_action(np.clip(label, self.action_space.low, self.action_space.high))

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate([self.actor.optimizer])
        losses = []
        for _ in range(gradient_steps):
            self._n_updates += 1
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            loss = ((self.actor(batch.observations) - batch.actions) ** 2).sum(dim=1).mean()
            self.actor.optimizer.zero_grad()
            loss.backward()
            self.actor.optimizer.step()
            losses.append(loss.item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/bc_loss", float(np.mean(losses)))
        self.logger.record("train/beta", self.beta())
        self.logger.record("train/dataset_size", self.replay_buffer.size())


def main(argv=None):
    p = common.build_parser("dagger", __doc__, total_steps=50_000, num_envs=1, reward_mode="sparse",
                            obs_modes=("state", "image"))
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--beta-decay", type=float, default=0.5,
                   help="the expert executes a step with probability beta_decay ** epoch (1 in the first epoch)")
    p.add_argument("--learning-starts", type=int, default=1000)
    p.add_argument("--train-freq", type=int, default=10, help="env steps between updates")
    p.add_argument("--gradient-steps", type=int, default=8, help="updates each time")
    args = p.parse_args(argv)
    args = common.finish_args(args, "dagger")
    if args.num_envs != 1:
        raise SystemExit("dagger.py labels one in-process env (--num-envs 1)")
    if args.demos:
        raise SystemExit("dagger.py takes its data from the scripted expert, not from --demos")
    if not 0.0 <= args.beta_decay <= 1.0:
        raise SystemExit(f"--beta-decay must lie in [0, 1], got {args.beta_decay}")
    from rlman_ms.experts import make_expert

    expert = make_expert(args.env_id, labeller=True)  # the variant fit for labelling a learner, where one exists
    image = args.obs_mode == "image"
    run = common.Run(args, "image" if image else "goal", off_policy=True)

    def build(venv):
        if image:  # SB3's NatureCNN in front of the actor; frames are scaled to [0, 1], not normalised
            policy = dict(policy="CnnPolicy", policy_kwargs=dict(net_arch=[256, 256], n_critics=1, **common.image_policy_kwargs(args)))
        else:
            policy = dict(policy="MultiInputPolicy", policy_kwargs=run.goal_policy_kwargs(net_arch=[256, 256, 256], n_critics=1))
        return DAgger(env=venv, learning_rate=args.lr, batch_size=args.batch_size, buffer_size=args.total_steps,
                      learning_starts=args.learning_starts, train_freq=args.train_freq, gradient_steps=args.gradient_steps,
                      action_noise=None, tensorboard_log=str(run.out / "tb"), seed=args.seed, device="cpu", verbose=0, **policy)

    def attach(model, venv):
        model.expert, model.beta_decay, model.epoch_episodes = expert, args.beta_decay, args.epoch_episodes

    return common.train(run, build, lambda path, venv: DAgger.load(path, env=venv, device="cpu"), after_build=attach,
                        normalize=not image)


if __name__ == "__main__":
    main()
