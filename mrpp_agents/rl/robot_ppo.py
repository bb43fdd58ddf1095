"""PPO with per-robot advantages over the team env: each robot is credited for its own reward.

Plain PPO on :class:`mrpp_env.MRPPTeamEnv` sees one scalar team reward per step, so
every robot's action gets the same advantage, mostly the other robots' noise. With
:class:`RobotPPO` each robot ``i`` of the team keeps its own trajectory inside the team
sample:

* rewards ``r_t,i`` = ``info["robot_rewards"]`` (the env's per-robot shaping), live mask
  ``m_t,i`` = ``info["robot_acted"]``;
* a per-robot critic ``V_i`` (:class:`RobotGNNPolicy`: an MLP on the robot's own final
  feature and the team's masked mean/max pooling, all through ``detach()``);
* per-robot GAE: a robot's trajectory ends when it reaches its goal (terminal, no
  bootstrap) or when the team episode is truncated (bootstrapped with ``V_i`` of the
  terminal observation);
* the clipped surrogate, value loss and entropy are means over live ``(t, i)`` entries,
  with advantages normalised over them; ratios are per robot.

The actor is unchanged (one GNN over the team, parameter sharing), so checkpoints are
interchangeable with :class:`~mrpp_agents.rl.policy.TeamGNNPolicy` runs: the same
:func:`~mrpp_agents.rl.policy.load_bc_weights` / :func:`~mrpp_agents.rl.policy.
export_policy_net`. This is independent-learner PPO with a shared, communicating actor
(as in MAPPO with per-agent values), not a new objective.
"""

from __future__ import annotations

import copy
from collections.abc import Generator
from typing import Any, NamedTuple

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import DictRolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import explained_variance, obs_as_tensor
from stable_baselines3.common.vec_env import VecEnv
from torch import Tensor, nn
from torch.nn import functional as F

from mrpp_agents.rl.policy import TeamGNNPolicy, load_bc_weights, tanh_mlp
from mrpp_agents.rl.shield import TeamShield, gumbel_like, masked_logits


class RobotGNNPolicy(TeamGNNPolicy):
    """:class:`TeamGNNPolicy` plus a per-robot critic and per-robot likelihoods.

    The per-robot critic (``robot_critic``) replaces the pooled team critic of the
    parent class (``mlp_extractor.critic`` and SB3's ``value_net``). Those two are
    still *built* and then dropped, because building them draws from torch's random
    generator: skipping them would change ``robot_critic``'s initial weights and so
    every seeded run made before they were dropped. They are no parameters, no
    optimizer state and no checkpoint entries; SB3's single-value methods
    (``forward``, ``evaluate_actions``, ``predict_values``) raise instead of using them.

    ``temperature`` τ (> 0, default 1): the trained stochastic policy is
    ``softmax(logits / τ)`` (rollout sampling, likelihoods, entropy). The deployed
    policy is the argmax of the logits, which τ does not change; τ < 1 puts the rollouts
    closer to it, so PPO improves the states deployment visits rather than those a
    noisier sampler visits.

    Shapes (batch ``B`` of team observations, ``N`` robots):
        - :meth:`robot_forward`: actions (B, N) int64, values (B, N), log_probs (B, N)
        - :meth:`robot_evaluate`: values, log_probs, entropy, each (B, N)
        - :meth:`robot_values`: (B, N)
    """

    def __init__(self, *args: Any, temperature: float = 1.0, **kwargs: Any) -> None:
        temperature = float(temperature)
        if not temperature > 0.0:
            raise ValueError(f"RobotGNNPolicy.temperature must be > 0, got {temperature}")
        self.temperature = temperature
        super().__init__(*args, **kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "temperature": self.temperature}

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.mlp_extractor.critic = None  # the unused team critic (class docstring)
        self.value_net = None
        trunk = tanh_mlp(3 * self.features_extractor.features + 1, self.value_hidden)
        self.robot_critic = nn.Sequential(*trunk, nn.Linear(self.value_hidden[-1], 1))
        trainable = [p for p in self.parameters() if p.requires_grad]
        self.optimizer = self.optimizer_class(trainable, lr=lr_schedule(1), **self.optimizer_kwargs)

    def _team_value(self, *args: Any, **kwargs: Any) -> Any:
        raise NotImplementedError(
            "RobotGNNPolicy has per-robot values only: use robot_forward, robot_evaluate "
            "or robot_values (RobotPPO does)"
        )

    forward = evaluate_actions = predict_values = _team_value

    def _features_and_logits(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        features = self.extract_features(obs, self.pi_features_extractor)
        heads = self.mlp_extractor
        logits = heads.forward_actor(features).reshape(features.shape[0], heads.n_robots, -1)
        if self.temperature != 1.0:
            logits = logits / self.temperature
        return features, logits

    def robot_logits(self, obs: dict[str, Tensor]) -> Tensor:
        """Per-robot logits (B, N, A) of the trained policy (the network's divided by
        ``temperature``), without running the critic."""
        return self._features_and_logits(obs)[1]

    def robot_heads(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Per-robot logits (B, N, A), as :meth:`robot_logits`, and values (B, N)."""
        features, logits = self._features_and_logits(obs)
        heads = self.mlp_extractor
        h, live = heads.split(features.detach())
        team = heads.pool(h, live)[:, None, :].expand(-1, heads.n_robots, -1)
        values = self.robot_critic(torch.cat([h, team], dim=2)).squeeze(-1)
        return logits, values

    def robot_forward(self, obs, deterministic: bool = False) -> tuple[Tensor, Tensor, Tensor]:
        logits, values = self.robot_heads(obs)
        dist = torch.distributions.Categorical(logits=logits)
        actions = logits.argmax(dim=-1) if deterministic else dist.sample()
        return actions, values, dist.log_prob(actions)

    def robot_evaluate(
        self, obs, actions: Tensor, allowed: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Values, log-probabilities and entropies (B, N) of ``actions``; with
        ``allowed`` (B, N, A) bool, of the categorical restricted to it (the shielded
        rollouts of :mod:`mrpp_agents.rl.shield`)."""
        logits, values = self.robot_heads(obs)
        return (values, *likelihoods(logits, actions, allowed))

    def robot_values(self, obs) -> Tensor:
        return self.robot_heads(obs)[1]


def likelihoods(
    logits: Tensor, actions: Tensor, allowed: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """Log-probabilities and entropies (B, N) of ``actions`` under ``logits`` (B, N, A),
    restricted to ``allowed`` (B, N, A) bool when given."""
    if allowed is not None:
        logits = masked_logits(logits, allowed)
    dist = torch.distributions.Categorical(logits=logits)
    return dist.log_prob(actions.long()), dist.entropy()


def kl_to(anchor_logits: Tensor, logits: Tensor) -> Tensor:
    """KL(softmax(anchor_logits) || softmax(logits)) per robot, (B, N) from (B, N, A)."""
    anchor = F.log_softmax(anchor_logits, dim=-1)
    return (anchor.exp() * (anchor - F.log_softmax(logits, dim=-1))).sum(-1)


class RobotBatch(NamedTuple):
    observations: dict[str, Tensor]
    actions: Tensor  # (B, N)
    old_values: Tensor  # (B, N)
    old_log_prob: Tensor  # (B, N)
    advantages: Tensor  # (B, N)
    returns: Tensor  # (B, N)
    live: Tensor  # (B, N) float
    allowed: Tensor  # (B, N, A) bool: the actions the rollout could sample


class RobotRolloutBuffer(DictRolloutBuffer):
    """Team observations with per-robot rewards, values, log-probs and live masks.

    Arrays of shape (n_steps, n_envs, N); GAE runs per robot (see the module docstring).
    """

    def __init__(self, *args: Any, n_robots: int, n_actions: int, **kwargs: Any) -> None:
        self.n_robots, self.n_actions = n_robots, n_actions
        super().__init__(*args, **kwargs)

    def reset(self) -> None:
        super().reset()
        shape = (self.buffer_size, self.n_envs, self.n_robots)
        for name in ("robot_rewards", "robot_values", "robot_log_probs"):
            setattr(self, name, np.zeros(shape, dtype=np.float32))
        self.robot_advantages = np.zeros(shape, dtype=np.float32)
        self.robot_returns = np.zeros(shape, dtype=np.float32)
        self.live = np.zeros(shape, dtype=np.float32)
        self.robot_ends = np.zeros(shape, dtype=np.float32)
        self.allowed = np.ones((*shape, self.n_actions), dtype=bool)

    def add_robots(
        self,
        obs: dict[str, np.ndarray],
        actions: np.ndarray,
        rewards: np.ndarray,
        values: Tensor,
        log_probs: Tensor,
        live: np.ndarray,
        ends: np.ndarray,
        allowed: np.ndarray | None = None,
    ) -> None:
        """One step: ``rewards``/``live``/``ends`` (n_envs, N); ``ends`` marks the last
        step of each robot's trajectory (it reached, or the team episode ended);
        ``allowed`` (n_envs, N, A) bool, the shield's masks (``None``: every action)."""
        p = self.pos
        for key in self.observations:
            self.observations[key][p] = np.array(obs[key])
        self.actions[p] = np.array(actions).reshape(self.n_envs, self.action_dim)
        self.robot_rewards[p] = rewards
        self.robot_values[p] = values.detach().cpu().numpy()
        self.robot_log_probs[p] = log_probs.detach().cpu().numpy()
        self.live[p] = live
        self.robot_ends[p] = ends
        self.allowed[p] = True if allowed is None else allowed
        self.pos += 1
        if self.pos == self.buffer_size:
            self.full = True

    def compute_robot_advantages(self, last_values: Tensor) -> None:
        """Per-robot GAE(λ); ``last_values`` (n_envs, N) bootstraps robots still live."""
        last = last_values.detach().cpu().numpy()
        gae = np.zeros((self.n_envs, self.n_robots), dtype=np.float32)
        for t in reversed(range(self.buffer_size)):
            next_values = last if t == self.buffer_size - 1 else self.robot_values[t + 1]
            go_on = 1.0 - self.robot_ends[t]
            delta = self.robot_rewards[t] + self.gamma * next_values * go_on - self.robot_values[t]
            gae = (delta + self.gamma * self.gae_lambda * go_on * gae) * self.live[t]
            self.robot_advantages[t] = gae
        self.robot_returns = self.robot_advantages + self.robot_values

    def get_robots(self, batch_size: int) -> Generator[RobotBatch, None, None]:
        total = self.buffer_size * self.n_envs
        order = np.random.permutation(total)  # noqa: NPY002 - SB3 seeds the global generator

        def flat(a: np.ndarray) -> np.ndarray:
            return a.reshape(total, *a.shape[2:])

        obs = {k: flat(v) for k, v in self.observations.items()}
        arrays = [
            flat(self.actions),
            flat(self.robot_values),
            flat(self.robot_log_probs),
            flat(self.robot_advantages),
            flat(self.robot_returns),
            flat(self.live),
        ]
        allowed = flat(self.allowed)
        for start in range(0, total, batch_size):
            idx = order[start : start + batch_size]
            yield RobotBatch(
                {k: self.to_torch(v[idx]) for k, v in obs.items()},
                *(self.to_torch(a[idx]) for a in arrays),
                torch.as_tensor(allowed[idx], device=self.device),
            )


class RobotPPO(PPO):
    """PPO over :class:`mrpp_env.MRPPTeamEnv` with per-robot advantages (module docstring).

    Use with ``policy=RobotGNNPolicy``. ``shield``: a :class:`~mrpp_agents.rl.shield.
    TeamShield` to roll out inside the safe execution (its masked-categorical samples and
    likelihoods), ``None`` for the raw sampled actions. ``bc_kl`` (≥ 0, default 0): the
    weight of a KL(π_anchor ‖ π) term in the loss, a mean over live robots of the full
    (unshielded, tempered) categoricals, where the anchor is a frozen copy of the actor
    set by :meth:`anchor_to` (the BC policy); it holds the states the advantages say
    little about near BC while larger steps move the others. Every other argument is
    :class:`PPO`'s.
    """

    def __init__(
        self, *args: Any, shield: TeamShield | None = None, bc_kl: float = 0.0, **kwargs: Any
    ) -> None:
        self.shield = shield
        self.bc_kl = float(bc_kl)
        self.anchor: RobotGNNPolicy | None = None
        super().__init__(*args, **kwargs)

    def anchor_to(self, state_dict: dict[str, Tensor]) -> None:
        """Freeze a copy of the policy with the actor weights ``state_dict`` (a
        :class:`~mrpp_agents.nn.PolicyNet` state dict) as the ``bc_kl`` anchor."""
        anchor = copy.deepcopy(self.policy)
        anchor.optimizer = None
        load_bc_weights(anchor, state_dict)
        anchor.requires_grad_(False)
        anchor.set_training_mode(False)
        self.anchor = anchor

    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.policy, RobotGNNPolicy):
            raise ValueError(f"RobotPPO needs RobotGNNPolicy, got {type(self.policy).__name__}")
        self.rollout_buffer = RobotRolloutBuffer(
            self.n_steps,
            self.observation_space,
            self.action_space,
            device=self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs,
            n_robots=self.policy.mlp_extractor.n_robots,
            n_actions=self.policy.mlp_extractor.n_actions,
        )

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RobotRolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        assert self._last_obs is not None, "No previous observation was provided"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        while n_steps < n_rollout_steps:
            with torch.no_grad():
                obs_tensor = obs_as_tensor(self._last_obs, self.device)
                actions, values, log_probs, allowed = self._sample(obs_tensor)
            new_obs, rewards, dones, infos = env.step(actions)
            if self.shield is not None:
                self.shield.observe(infos, dones)
            self.num_timesteps += env.num_envs
            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1

            robot_rewards = np.stack([info["robot_rewards"] for info in infos])
            live = np.stack([info["robot_acted"] for info in infos]).astype(np.float32)
            active_next = np.asarray(new_obs["active"], dtype=np.float32)
            ends = live * (1.0 - active_next)  # reached this step
            for idx, done in enumerate(dones):
                if not done:
                    continue
                ends[idx] = live[idx]  # every live robot's trajectory ends with the episode
                terminal = infos[idx].get("terminal_observation")
                if terminal is not None and infos[idx].get("TimeLimit.truncated", False):
                    with torch.no_grad():
                        term_obs = self.policy.obs_to_tensor(terminal)[0]
                        term_values = self.policy.robot_values(term_obs)[0].cpu().numpy()
                    still = np.asarray(terminal["active"], dtype=np.float32)
                    robot_rewards[idx] += self.gamma * term_values * still * live[idx]
            rollout_buffer.add_robots(
                self._last_obs, actions, robot_rewards, values, log_probs, live, ends, allowed
            )
            self._last_obs = new_obs
            self._last_episode_starts = dones
        with torch.no_grad():
            last_values = self.policy.robot_values(obs_as_tensor(new_obs, self.device))
        rollout_buffer.compute_robot_advantages(last_values)
        if self.shield is not None:
            for rule, rate in self.shield.pop_stats().items():
                if rule != "decisions":
                    self.logger.record(f"rollout/shield_{rule}", rate)
        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _sample(
        self, obs: dict[str, Tensor]
    ) -> tuple[np.ndarray, Tensor, Tensor, np.ndarray | None]:
        """Actions (n_envs, N) to execute, values, log-probs and the shield's masks
        (``None`` without a shield)."""
        if self.shield is None:
            actions, values, log_probs = self.policy.robot_forward(obs)
            return actions.cpu().numpy(), values, log_probs, None
        logits, values = self.policy.robot_heads(obs)
        actions, allowed = self.shield.sample(
            self._last_obs, logits.cpu().numpy(), gumbel_like(logits).numpy()
        )
        mask = torch.as_tensor(allowed, device=logits.device)
        dist = torch.distributions.Categorical(logits=masked_logits(logits, mask))
        log_probs = dist.log_prob(torch.as_tensor(actions, device=logits.device))
        return actions, values, log_probs, allowed

    def train(self) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip_range = self.clip_range(self._current_progress_remaining)
        buffer: RobotRolloutBuffer = self.rollout_buffer
        pg_losses, value_losses, entropy_losses, clip_fractions, kls = [], [], [], [], []
        anchor_kls: list[float] = []
        if self.bc_kl > 0 and self.anchor is None:
            raise RuntimeError("RobotPPO.bc_kl > 0 needs an anchor: call anchor_to first")
        continue_training = True
        for _ in range(self.n_epochs):
            for batch in buffer.get_robots(self.batch_size):
                mask = batch.live
                n_live = mask.sum().clamp(min=1.0)
                logits, values = self.policy.robot_heads(batch.observations)
                log_prob, entropy = likelihoods(logits, batch.actions, batch.allowed)
                adv = batch.advantages
                if self.normalize_advantage:
                    mean = (adv * mask).sum() / n_live
                    std = (((adv - mean) ** 2 * mask).sum() / n_live).sqrt()
                    adv = (adv - mean) / (std + 1e-8)
                log_ratio = log_prob - batch.old_log_prob
                ratio = torch.exp(log_ratio)
                surrogate = torch.min(
                    adv * ratio, adv * torch.clamp(ratio, 1 - clip_range, 1 + clip_range)
                )
                policy_loss = -(surrogate * mask).sum() / n_live
                value_loss = (F.mse_loss(values, batch.returns, reduction="none") * mask).sum()
                value_loss = value_loss / n_live
                entropy_loss = -(entropy * mask).sum() / n_live
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                if self.bc_kl > 0:
                    with torch.no_grad():
                        anchor_logits = self.anchor.robot_logits(batch.observations)
                    anchor_kl = (kl_to(anchor_logits, logits) * mask).sum() / n_live
                    loss = loss + self.bc_kl * anchor_kl
                    anchor_kls.append(anchor_kl.item())
                with torch.no_grad():
                    kl = (((ratio - 1) - log_ratio) * mask).sum() / n_live
                    clipped = ((ratio - 1).abs() > clip_range).float()
                    clip_fractions.append(float((clipped * mask).sum() / n_live))
                kls.append(kl.item())
                pg_losses.append(policy_loss.item())
                value_losses.append(value_loss.item())
                entropy_losses.append(entropy_loss.item())
                if self.target_kl is not None and kl > 1.5 * self.target_kl:
                    continue_training = False
                    break
                self.policy.optimizer.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            self._n_updates += 1
            if not continue_training:
                break
        live = buffer.live.reshape(-1) > 0
        ev = explained_variance(
            buffer.robot_values.reshape(-1)[live], buffer.robot_returns.reshape(-1)[live]
        )
        self.logger.record("train/policy_gradient_loss", float(np.mean(pg_losses)))
        self.logger.record("train/value_loss", float(np.mean(value_losses)))
        self.logger.record("train/entropy_loss", float(np.mean(entropy_losses)))
        self.logger.record("train/approx_kl", float(np.mean(kls)))
        self.logger.record("train/clip_fraction", float(np.mean(clip_fractions)))
        if anchor_kls:
            self.logger.record("train/bc_kl", float(np.mean(anchor_kls)))
        self.logger.record("train/explained_variance", float(ev))
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/clip_range", clip_range)
