"""The paper's image-based reach: DQN on the 64 x 64 grey endoscope frame of
RlmanReachTarget-v1, with discrete tool steps along +-x, +-y, +-z and stay (half steps, 2.5 mm, by
default: baselines.wrappers.DiscreteStepActions).

The paper's setting is the default. `views: two_views` gives the policy the task's closer
endoscope and a side camera as two grey channels (one frame hides the depth along the view ray);
`reward_shaping: progress` trains on the distance gained per step (baselines.wrappers
.ProgressReward) instead of the env's reward (the tests and the reported returns stay the env's).
With expert_episodes, scripted-expert transitions join every update as in DQfD (TD + large-margin
loss); with aux_weight, an auxiliary loss trains the keypoint encoder to locate the tool and the
target (aux_parts), optionally pretrained on frames before the first env step (aux_pretrain_*).
"""
from __future__ import annotations

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer
from tqdm import tqdm

from baselines.config import FLOAT, INT, LIST, NONE, STR, Param, non_negative, positive, probability
from baselines.features import image_policy_kwargs
from baselines.run import max_steps
from baselines.run import train as run_training
from baselines.wrappers import (AUX_PARTS, REGRESSED_PARTS, DiscreteStepActions, ProgressReward, ToolToGoalInfo,
                                discrete_expert_action, find_wrapper)

OFF_POLICY = True
DEMO_SEED_BASE = 500_000  # expert episodes use seeds DEMO_SEED_BASE + 1000 * seed + i: apart from training's and tests'
AUX_SEED_BASE = 700_000  # the same for the episodes of aux_pretrain_frames
AUX_STEPS_PER_EPISODE = 8  # random steps from each random tool start: frames near it, one reset per 8 frames
# with aux_pretrain_expert: 48 steps, enough for a noisy expert walk from a random start (mean L1 distance to the
# target 10 cm, 40 lattice steps) to come near the target and hover there, where the policy needs the read-out's precision
AUX_EXPERT_STEPS_PER_EPISODE = 48
AUX_LOSS_WINDOW = 100  # aux_pretrain_loss compares the mean loss of the last 100 updates



PARAMS = {
    "lr": Param(3e-4, FLOAT, "learning rate", check=positive),
    "buffer_size": Param(20_000, INT, "frames kept (2 x 4 kB each)", check=positive),
    "batch_size": Param(64, INT, "minibatch size", check=positive),
    "gamma": Param(0.95, FLOAT, "discount", check=probability),
    "learning_starts": Param(1000, INT, "random steps before the first update", check=non_negative),
    "exploration_fraction": Param(0.3, FLOAT, "share of training over which epsilon falls to 0.05", check=probability),
    "step_fraction": Param(0.5, FLOAT, "discrete step length / sigma (1 = 5 mm)", check=lambda v: None if 0 < v <= 1 else "must lie in (0, 1]"),
    "reward_shaping": Param("none", STR, "progress: train on the distance gained per step, +1 while successful", choices=("none", "progress")),
    "gradient_steps": Param(1, INT, "updates every 4 env steps", check=positive),
    "target_update_interval": Param(1000, INT, "env steps between target network syncs", check=positive),
    "net_arch": Param(None, LIST + NONE, "Q-head layers after the CNN (default SB3's)"),
    "cnn": Param("nature", STR, "image encoder: SB3's NatureCNN or baselines.features.KeypointFeatures", choices=("nature", "keypoints")),
    "keypoint_stride": Param(1, INT, "cnn keypoints: stride of the second convolution (1: 32 x 32 maps; 2: 16 x 16, a quarter of the compute)",
                             choices=(1, 2)),
    "expert_episodes": Param(0, INT, "scripted-expert episodes in a demo buffer (DQfD TD + margin loss; 0: plain DQN)", check=non_negative),
    "demo_batch_size": Param(64, INT, "demo transitions per update", check=positive),
    "margin": Param(0.8, FLOAT, "large-margin loss: the expert's action leads by this", check=non_negative),
    "margin_weight": Param(1.0, FLOAT, "weight of the margin loss", check=non_negative),
    "demo_pretrain_steps": Param(0, INT, "updates on the demos alone before the first env step", check=non_negative),
    "aux_weight": Param(0.0, FLOAT, "weight of the auxiliary loss (cnn keypoints; 0: none)", check=non_negative),
    "aux_parts": Param(["offset"], LIST, f"what the auxiliary loss trains, from {list(AUX_PARTS)}",
                       check=lambda v: None if v and all(p in AUX_PARTS for p in v) else f"must be a non-empty list from {list(AUX_PARTS)}"),
    "aux_pixel_weight": Param(1.0, FLOAT, "weight of the pixels part's KL divergence beside the read-out's squared error", check=positive),
    "aux_pretrain_frames": Param(0, INT, "frames from random tool starts for aux_pretrain_steps (outside total_steps)", check=non_negative),
    "aux_pretrain_steps": Param(0, INT, "updates of the auxiliary loss alone before the first env step (at most)", check=non_negative),
    "aux_pretrain_loss": Param(0.0, FLOAT, f"stop the aux pretraining once the mean loss of the last {AUX_LOSS_WINDOW} updates is below this", check=non_negative),
    "aux_pretrain_expert": Param(0.0, FLOAT, "probability that a pretraining frame's step is the scripted expert's", check=probability),
}


def kind(cfg) -> str:
    return "image"


def check(cfg) -> list[str]:
    """The settings that only make sense together."""
    rules = [
        (cfg.num_envs != 1, "num_envs: dqn_image trains one env in-process (1)"),
        (cfg.obs_mode != "image", "obs_mode: dqn_image trains on images"),
        (bool(cfg.demos), "demos: dqn_image takes its demonstrations from the scripted expert (expert_episodes)"),
        (cfg.demo_pretrain_steps and not cfg.expert_episodes, "demo_pretrain_steps: needs expert_episodes"),
        (cfg.aux_weight and cfg.cnn != "keypoints", "aux_weight: reads out KeypointFeatures' aux head, needs cnn keypoints"),
        (cfg.keypoint_stride != 1 and cfg.cnn != "keypoints", "keypoint_stride: a setting of cnn keypoints"),
        ((cfg.aux_pretrain_frames > 0) != (cfg.aux_pretrain_steps > 0), "aux_pretrain_frames and aux_pretrain_steps go together"),
        ((cfg.aux_pretrain_loss or cfg.aux_pretrain_expert) and not cfg.aux_pretrain_steps,
         "aux_pretrain_loss and aux_pretrain_expert set the aux pretraining: they need aux_pretrain_steps"),
        (cfg.aux_pretrain_steps and not cfg.aux_weight, "aux_pretrain_steps: trains the auxiliary read-out, needs aux_weight"),
        (cfg.env_id != "RlmanReachTarget-v1", "env_id: dqn_image's discrete steps and expert are RlmanReachTarget-v1's"),
    ]
    return [msg for bad, msg in rules if bad]


def wrap_env(cfg):
    return lambda env: DiscreteStepActions(env, cfg.step_fraction)


def load(path, venv, cfg):
    # a model saved with an AuxReplayBuffer holds its class by reference: give it this module's
    custom = dict(replay_buffer_class=AuxReplayBuffer) if cfg.aux_weight else None
    return DQNDemo.load(path, env=venv, device="cpu", custom_objects=custom)


class AuxReplayBuffer(ReplayBuffer):
    """SB3's ReplayBuffer that also keeps, for each transition, info[aux_key] (a training-time
    quantity from the simulator; by default ToolToGoalInfo's auxiliary target at the
    transition's observation), and hands the sampled rows' values out as `last_aux` after each
    sample()."""

    def __init__(self, *args, aux_key: str = "obs_aux_target", aux_dim: int = 3, **kwargs):
        super().__init__(*args, **kwargs)
        self.aux_key = aux_key
        self.aux = np.zeros((self.buffer_size, self.n_envs, aux_dim), dtype=np.float32)
        self.last_aux = None

    def add(self, obs, next_obs, action, reward, done, infos):
        for env, info in enumerate(infos):
            if self.aux_key not in info:
                raise KeyError(f"AuxReplayBuffer needs info[{self.aux_key!r}]; the info has {sorted(info)}")
            self.aux[self.pos, env] = info[self.aux_key]
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds, env=None):
        if self.n_envs != 1:
            raise ValueError("AuxReplayBuffer samples one env's transitions (n_envs=1)")
        self.last_aux = th.as_tensor(self.aux[batch_inds, 0], device=self.device)
        return super()._get_samples(batch_inds, env)


PIXEL_MAP_SIGMA_CELLS = 1.0  # width of the target distribution of keypoint_map_kl, in keypoint-map cells


def keypoint_map_kl(log_weights: th.Tensor, coords: th.Tensor) -> th.Tensor:
    """KL divergence from a Gaussian bump (PIXEL_MAP_SIGMA_CELLS wide) at each view's target and
    tool-tip frame positions to the spatial softmax of keypoints 0 and 1 of that view
    (KeypointFeatures.last_log_weights, (B, views, K, h, w)); coords (B, 4 * views) as
    ToolToGoalInfo's "pixels" part. Unlike a loss on the expected coordinates, its gradient
    reaches the right cells however little weight the map gives them at first. Points outside
    a frame are left out of the mean."""
    batch, views, _, h, w = log_weights.shape
    points = coords.reshape(batch, views, 2, 2)  # (target, tool) x (column, row), [-1, 1]
    centres = lambda n: (th.arange(n, dtype=coords.dtype, device=coords.device) + 0.5) / n * 2.0 - 1.0
    sigma = PIXEL_MAP_SIGMA_CELLS * 2.0 / w
    bump = lambda cells, at: th.exp(-0.5 * ((cells - at[..., None]) / sigma) ** 2)
    target = bump(centres(h), points[..., 1])[..., :, None] * bump(centres(w), points[..., 0])[..., None, :]
    target = (target / target.sum(dim=(-2, -1), keepdim=True).clamp_min(1e-12)).flatten(-2)
    log_p = log_weights[:, :, :2].flatten(-2)
    kl = (target * (th.log(target.clamp_min(1e-12)) - log_p)).sum(dim=-1)  # (B, views, 2)
    inside = (points.abs() <= 1.0).all(dim=-1).to(kl.dtype)
    return (kl * inside).sum() / inside.sum().clamp_min(1.0)


class DQNDemo(DQN):
    """DQN with demonstrations in the manner of DQfD (Hester et al. 2018): a second replay
    buffer holds the scripted expert's transitions, every update adds a batch of them to the TD
    loss and a large-margin loss on them, max_a [Q(s, a) + margin (a != a_E)] - Q(s, a_E), which
    makes the expert's action the greedy one by a margin, and the network can be pretrained on
    the demonstrations alone before the first env step. Without a demo buffer it is SB3's DQN."""

    demo_buffer = None
    demo_batch_size = 64
    margin = 0.8
    margin_weight = 1.0
    aux_weight = 0.0
    aux_pixel_dims = 0  # trailing numbers of the aux target that are frame positions (the "pixels" part)
    aux_pixel_weight = 1.0

    def _excluded_save_params(self) -> list[str]:
        return super()._excluded_save_params() + ["demo_buffer"]  # re-collected from the seed on load

    def _losses(self, batch):
        """Q-values of the batch, its TD loss and the encoder's features of its observations
        (kept for the auxiliary read-out, so the encoder runs once per batch)."""
        with th.no_grad():
            next_q = self.q_net_target(batch.next_observations).max(dim=1).values.reshape(-1, 1)
            target = batch.rewards + (1 - batch.dones) * self.gamma * next_q
        features = self.q_net.extract_features(batch.observations, self.q_net.features_extractor)
        q = self.q_net.q_net(features)
        taken = q.gather(1, batch.actions.long())
        return q, F.smooth_l1_loss(taken, target), features

    def demo_update(self, batch_size: int) -> tuple[th.Tensor, float, float]:
        demos = self.demo_buffer.sample(self.demo_batch_size)
        q, td_demo, _ = self._losses(demos)
        expert = demos.actions.long()
        margins = th.full_like(q, self.margin).scatter(1, expert, 0.0)
        margin_loss = ((q + margins).max(dim=1).values - q.gather(1, expert)[:, 0]).mean()
        return td_demo + self.margin_weight * margin_loss, td_demo.item(), margin_loss.item()

    def aux_loss(self, features: th.Tensor, targets: th.Tensor) -> tuple[th.Tensor, float]:
        """The auxiliary loss of a batch's observations (their features, from the encoder's last
        forward pass) against their targets (AuxReplayBuffer's values or pretraining's): the mean
        squared error of the linear read-out of the regressed parts, plus aux_pixel_weight times
        keypoint_map_kl of the trailing aux_pixel_dims frame positions. Returns it and the KL."""
        encoder = self.q_net.features_extractor
        regressed = targets.shape[1] - self.aux_pixel_dims
        loss = F.mse_loss(encoder.aux_head(features), targets[:, :regressed]) if regressed else features.new_zeros(())
        if not self.aux_pixel_dims:
            return loss, 0.0
        kl = keypoint_map_kl(encoder.last_log_weights, targets[:, regressed:])
        return loss + self.aux_pixel_weight * kl, kl.item()

    def train(self, gradient_steps: int, batch_size: int = 100) -> None:
        if self.demo_buffer is None and not self.aux_weight:
            return super().train(gradient_steps, batch_size)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        logs = []
        for _ in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            _, td_agent, features = self._losses(batch)
            loss, log = td_agent, dict(loss=td_agent.item())
            if self.aux_weight:
                aux, kl = self.aux_loss(features, self.replay_buffer.last_aux)
                loss, log["aux_loss"] = loss + self.aux_weight * aux, aux.item()
                if self.aux_pixel_dims:
                    log["aux_pixel_kl"] = kl
            if self.demo_buffer is not None:
                demo_loss, log["demo_td_loss"], log["margin_loss"] = self.demo_update(batch_size)
                loss = loss + demo_loss
            self._step(loss)
            logs.append(log)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key in logs[0]:
            self.logger.record(f"train/{key}", float(np.mean([log[key] for log in logs])))

    def _step(self, loss):
        self.policy.optimizer.zero_grad()
        loss.backward()
        th.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
        self.policy.optimizer.step()

    def pretrain_on_demos(self, steps: int, progress: bool = True) -> None:
        """steps updates on the demonstrations alone (TD + margin), the target network synced
        every target_update_interval updates, before the first env step."""
        self.policy.set_training_mode(True)
        first = None
        for i in tqdm(range(steps), desc="demo pretraining", disable=not progress, mininterval=5):
            loss, td_demo, margin_loss = self.demo_update(self.batch_size)
            self._step(loss)
            first = first if first is not None else margin_loss
            if (i + 1) % self.target_update_interval == 0:
                self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.policy.set_training_mode(False)
        print(f"demo pretraining: {steps} updates, margin loss {first:.4f} -> {margin_loss:.4f}, demo TD loss {td_demo:.4f}")

    def pretrain_aux(self, frames: np.ndarray, targets: np.ndarray, steps: int, seed: int, progress: bool = True,
                     stop_loss: float = 0.0) -> int:
        """Up to steps updates of the auxiliary loss alone on (frames, targets) (collect_aux_frames), batch
        batch_size: the encoder learns to locate the tool and the target before the first env step,
        which training on the replay frames alone is slow to reach (the read-out's loss took 14 to over
        35k env steps, by seed, to reach 0.006 in the runs without it). With stop_loss > 0 it stops once the
        mean loss of the last AUX_LOSS_WINDOW updates is below stop_loss (a fixed count left the loss at
        0.0053 to 0.038 by seed). The target network is synced after. Returns the updates run."""
        if self.q_net.features_extractor.aux_head is None and not self.aux_pixel_dims:
            raise ValueError("pretrain_aux needs an encoder with an aux head or pixel targets (aux_weight with cnn keypoints)")
        generator = th.Generator().manual_seed(seed)
        targets = th.as_tensor(targets)
        self.policy.set_training_mode(True)
        losses = []
        tail = lambda part: float(np.mean(part)) if part else float("nan")
        bar = tqdm(range(steps), desc="aux pretraining", disable=not progress, mininterval=5)
        for _ in bar:
            rows = th.randint(0, len(frames), (self.batch_size,), generator=generator)
            obs = th.as_tensor(frames[rows.numpy()], device=self.device)
            features = self.q_net.extract_features(obs, self.q_net.features_extractor)
            loss, _ = self.aux_loss(features, targets[rows])
            self._step(self.aux_weight * loss)
            losses.append(loss.item())
            if len(losses) % AUX_LOSS_WINDOW == 0:
                recent = tail(losses[-AUX_LOSS_WINDOW:])
                bar.set_postfix(aux_loss=f"{recent:.4f}")
                if recent < stop_loss:
                    break
        bar.close()
        self.q_net_target.load_state_dict(self.q_net.state_dict())
        self.policy.set_training_mode(False)
        print(f"aux pretraining: {len(losses)} updates on {len(frames)} frames, aux loss "
              f"{tail(losses[:AUX_LOSS_WINDOW]):.4f} -> {tail(losses[-AUX_LOSS_WINDOW:]):.4f}")
        return len(losses)


def collect_expert_demos(run, model, episodes: int, seed: int, reward_wrap=None, progress: bool = True):
    """A ReplayBuffer of `episodes` scripted-expert episodes on the run's training env (same
    frames, actions and, with reward_wrap, the same shaped reward as training), seeded from the
    run's seed, laid out as the model's observations (SB3's channels-first images)."""
    env = run.make_one()
    env = reward_wrap(env) if reward_wrap is not None else env
    steps = env.spec.max_episode_steps if env.spec and env.spec.max_episode_steps else max_steps(run.cfg.env_id)
    buffer = ReplayBuffer(episodes * steps, model.observation_space, model.action_space, device="cpu",
                          handle_timeout_termination=False)
    actions = find_wrapper(env, DiscreteStepActions)
    chw = lambda frame: np.transpose(frame, (2, 0, 1))[None]
    successes = 0
    for i in tqdm(range(episodes), desc="expert demos", unit="episode", disable=not progress, mininterval=5):
        obs, _ = env.reset(seed=DEMO_SEED_BASE + 1000 * seed + i)
        for _ in range(steps):
            action = discrete_expert_action(actions)
            next_obs, reward, term, trunc, info = env.step(action)
            buffer.add(chw(obs), chw(next_obs), np.array([[action]]), np.array([reward], dtype=np.float32),
                       np.array([term], dtype=np.float32), [{}])
            obs = next_obs
            if term or trunc:
                break
        successes += int(bool(info.get("success", False)))
    env.close()
    print(f"expert demos: {episodes} episodes, {buffer.size()} transitions, success at the end {successes / episodes:.2f}")
    return buffer


def collect_aux_frames(run, frames: int, seed: int, parts, expert_prob: float = 0.0, progress: bool = True):
    """frames training frames (SB3's channels-first layout) and their auxiliary targets
    (ToolToGoalInfo's parts) for DQNDemo.pretrain_aux: episodes of the run's env with the tool's
    start randomised too (tool_pos: frames over the whole tool box, not only near p_home), each
    AUX_STEPS_PER_EPISODE uniformly random discrete steps, seeded from the run's seed. With
    expert_prob > 0 each step is the scripted expert's (discrete_expert_action) with that
    probability, else random, for AUX_EXPERT_STEPS_PER_EPISODE steps: noisy walks that approach the
    target and hover near it, the frames where success is decided. These are simulator steps
    outside the training budget (total_steps); the summary records them."""
    probe = run.make_one()
    randomization = sorted(set(probe.unwrapped.randomized) | {"tool_pos"})
    probe.close()
    env = ToolToGoalInfo(run.make_one(randomization=randomization), parts)
    actions = find_wrapper(env, DiscreteStepActions)
    steps_per_episode = AUX_EXPERT_STEPS_PER_EPISODE if expert_prob > 0 else AUX_STEPS_PER_EPISODE
    rng = np.random.default_rng(AUX_SEED_BASE + seed)
    images, targets = [], []
    with tqdm(total=frames, desc="aux frames", unit="frame", disable=not progress, mininterval=5) as bar:
        episode = 0
        while len(images) < frames:
            obs, _ = env.reset(seed=AUX_SEED_BASE + 1000 * seed + episode)
            episode += 1
            for _ in range(min(steps_per_episode, frames - len(images))):
                expert = rng.random() < expert_prob
                action = discrete_expert_action(actions) if expert else int(rng.integers(env.action_space.n))
                next_obs, _, _, _, info = env.step(action)
                images.append(np.transpose(obs, (2, 0, 1)))
                targets.append(info["obs_aux_target"])  # the target of the frame the step was taken on
                obs = next_obs
                bar.update(1)
    env.close()
    return np.stack(images), np.stack(targets)


def train(run) -> dict:
    cfg = run.cfg

    def wrap_train_env(env):
        if cfg.reward_shaping == "progress":
            env = ProgressReward(env, cfg.step_fraction * env.unwrapped.step_size)  # the discrete step's length
        return ToolToGoalInfo(env, cfg.aux_parts) if cfg.aux_weight else env

    run.wrap_train_env = wrap_train_env

    def pixel_dims(venv) -> int:
        views = venv.observation_space.shape[-1]  # one grey channel per camera (the venv's frames are H x W x C)
        return 4 * views if "pixels" in cfg.aux_parts else 0

    def build(venv):
        keypoint_kwargs = dict(map_stride=cfg.keypoint_stride) if cfg.cnn == "keypoints" else {}
        buffer = {}
        if cfg.aux_weight:
            head_dim = 3 * len([part for part in cfg.aux_parts if part in REGRESSED_PARTS])
            keypoint_kwargs["aux_dim"] = head_dim
            buffer = dict(replay_buffer_class=AuxReplayBuffer, replay_buffer_kwargs=dict(aux_dim=head_dim + pixel_dims(venv)))
        policy_kwargs = image_policy_kwargs(cfg.cnn, **keypoint_kwargs) | ({} if cfg.net_arch is None else dict(net_arch=list(cfg.net_arch)))
        return DQNDemo("CnnPolicy", venv, policy_kwargs=policy_kwargs, **buffer, learning_rate=cfg.lr, buffer_size=cfg.buffer_size,
                       batch_size=cfg.batch_size, learning_starts=cfg.learning_starts, gamma=cfg.gamma, train_freq=4,
                       gradient_steps=cfg.gradient_steps, target_update_interval=cfg.target_update_interval,
                       exploration_fraction=cfg.exploration_fraction, exploration_final_eps=0.05,
                       tensorboard_log=str(run.out / "tb"), seed=cfg.seed, device="cpu", verbose=0)

    def attach_demos(model, venv):
        model.aux_weight = cfg.aux_weight
        model.aux_pixel_dims, model.aux_pixel_weight = (pixel_dims(venv) if cfg.aux_weight else 0), cfg.aux_pixel_weight
        if cfg.aux_pretrain_steps and model.num_timesteps == 0:  # a fresh run, not a resumed one
            frames, targets = collect_aux_frames(run, cfg.aux_pretrain_frames, cfg.seed, cfg.aux_parts,
                                                 cfg.aux_pretrain_expert, progress=run.progress_bar)
            updates = model.pretrain_aux(frames, targets, cfg.aux_pretrain_steps, cfg.seed,
                                         progress=run.progress_bar, stop_loss=cfg.aux_pretrain_loss)
            run.progress.extra.update(aux_pretrain_frames=len(frames), aux_pretrain_updates=updates)
            run.write_start_row(model, venv)
        if cfg.expert_episodes:
            model.demo_buffer = collect_expert_demos(run, model, cfg.expert_episodes, cfg.seed, wrap_train_env,
                                                     progress=run.progress_bar)
            model.demo_batch_size, model.margin, model.margin_weight = cfg.demo_batch_size, cfg.margin, cfg.margin_weight
            if cfg.demo_pretrain_steps and model.num_timesteps == 0:  # a fresh run, not a resumed one
                model.pretrain_on_demos(cfg.demo_pretrain_steps, progress=run.progress_bar)
                run.write_start_row(model, venv)

    return run_training(run, build, normalize=False, after_build=attach_demos, learning_starts=cfg.learning_starts)
