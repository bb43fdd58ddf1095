"""A stable-baselines3 actor-critic around the behaviour-cloned :class:`PolicyNet`.

The policy reads the padded team observation of :class:`mrpp_env.MRPPTeamEnv` and runs
*one* network on every robot (parameter sharing) while the interaction layers pass
messages over the team graph, exactly as :class:`mrpp_agents.policies.protocol.TorchPolicy` does:

.. code-block:: text

    local_map (B, N, C, d, d) --encoder--> h0 (B·N, F) --hops x layer(edges of live robots)-->
    h (B·N, F) --+--> mapper (BC weights) --> logits (B, N, 9) --> MultiCategorical (actor)
                 +--> stop-grad, masked mean/max pool over live robots --> MLP --> V (critic)

* :class:`TeamGraphExtractor` — a ``BaseFeaturesExtractor``: encoder + interaction
  layers; features ``[h.flatten(), active]`` of size ``N·F + N``.
* :class:`TeamHeads` — SB3's ``mlp_extractor`` slot: the action mapper (actor latent =
  per-robot logits, flattened) and the critic MLP. SB3's ``action_net`` is the identity.
* :class:`TeamGNNPolicy` — the ``ActorCriticPolicy`` that wires them.
  :func:`load_bc_weights` copies a BC state dict in; :func:`export_policy_net` gives the
  actor back as a plain :class:`PolicyNet` (what ``mrpp evaluate`` loads).

Choices, named:

* **Joint policy, factorised per robot.** The action distribution is a product of one
  categorical per robot (SB3's ``MultiCategoricalDistribution``). A finished robot's
  logits are pinned to a certain STOP (log-probability 0, entropy 0), so it adds nothing
  to the PPO ratio, the entropy bonus or the gradient.
* **Centralised critic on a stop-gradient.** The value head pools the robots' final
  features with ``detach()``: value-loss gradients never reach the BC weights, so an
  untrained critic cannot wreck them in the first updates (the usual failure of RL
  fine-tuning from imitation).
* **BatchNorm frozen.** The encoder always runs in ``eval()`` mode (BC running
  statistics): PPO minibatches are not the BC batches, and with it the PPO policy equals
  the BC policy before any update.
* **``freeze_encoder``** (``True`` here; ``FinetuneConfig`` defaults to ``False``, held
  by its BC anchor): the CNN encoder's weights stay at their BC values and run under
  ``no_grad`` — on a 2-core CPU an update is about 3x cheaper
  (``benchmarks/finetune_update_speed.py``: 1.0–1.3 s against 3.1–3.2 s for 128 team
  steps x 2 epochs, 15 robots), and only the communication and decision layers adapt.
  ``False`` trains everything.
* Only live robots are encoded (finished robots' rows are zeros and never enter the
  network); edges join live robots flagged in each other's ``neighbor_mask``, with
  ``(r, theta)`` from ``neighbor_offset`` as in :func:`mrpp_env.graph_from_observations`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import Tensor, nn

from mrpp_agents.nn import PolicyNet
from mrpp_agents.nn.encoder import ActionMapper
from mrpp_env.config import STOP_ACTION


def _team_size(observation_space: spaces.Dict) -> tuple[int, int, int]:
    """``(N, C, d)`` of a :func:`mrpp_env.team_env.team_observation_space`."""
    if not isinstance(observation_space, spaces.Dict) or "active" not in observation_space.spaces:
        raise ValueError(
            "the team policy needs the observation space of mrpp_env.MRPPTeamEnv "
            f"(a Dict with 'local_map', 'neighbor_mask', 'neighbor_offset', 'active'), "
            f"got {observation_space}"
        )
    n, c, d, _ = observation_space["local_map"].shape
    return int(n), int(c), int(d)


def team_graph(
    active: Tensor, neighbor_mask: Tensor, neighbor_offset: Tensor
) -> tuple[Tensor, Tensor]:
    """Batched communication graph of the live robots of ``B`` teams.

    Args:
        active: (B, N) 1.0 for live robots.
        neighbor_mask: (B, N, N), row ``i`` = robot ``i``'s ``neighbor_mask``.
        neighbor_offset: (B, N, N, 2) metres, ``[b, i, j] = p_j - p_i``.

    Returns:
        ``edge_index`` (2, E) int64 over the ``B·N`` flattened nodes (row 0 source ``j``,
        row 1 target ``i``; no edge crosses teams) and ``edge_attr`` (E, 2) float32
        ``(r_ij [m], theta_ij [rad])``.
    """
    live = active > 0.5
    link = (neighbor_mask > 0.5) & live[:, :, None] & live[:, None, :]
    team, target, source = torch.nonzero(link, as_tuple=True)
    n = active.shape[1]
    offset = neighbor_offset[team, target, source].float()
    edge_attr = torch.stack(
        [torch.linalg.vector_norm(offset, dim=1), torch.atan2(offset[:, 1], offset[:, 0])], dim=1
    )
    edge_index = torch.stack([team * n + source, team * n + target])
    return edge_index, edge_attr


class TeamGraphExtractor(BaseFeaturesExtractor):
    """Encoder + interaction layers of a :class:`PolicyNet` over padded team observations.

    Args:
        observation_space: :func:`mrpp_env.team_env.team_observation_space`.
        net_config: :meth:`PolicyNet.config` of the BC network.
        freeze_encoder: keep the encoder's weights fixed (run under ``no_grad``).

    Shapes:
        - **input:** the team observation dict, batch ``B``
        - **output:** (B, N·F + N): per-robot features ``h`` (row-major ``(N, F)``)
          followed by ``active``
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        net_config: dict[str, Any],
        freeze_encoder: bool = True,
    ) -> None:
        n, c, d = _team_size(observation_space)
        net = PolicyNet.from_config(net_config)
        if net.map_size != d:
            raise ValueError(f"net_config map_size {net.map_size} != the env's local_map_size {d}")
        if net.in_channels != c:
            raise ValueError(
                f"net_config in_channels {net.in_channels} != the env's {c} local-map "
                "channels (EnvConfig.map_channels: 3, +1 with trail_length > 0, +1 with "
                "memory_scale > 0)"
            )
        super().__init__(observation_space, features_dim=n * net.features + n)
        self.n_robots, self.features = n, net.features
        self.freeze_encoder = bool(freeze_encoder)
        self.encoder = net.encoder
        self.layers = net.layers
        self.encoder.requires_grad_(not self.freeze_encoder)
        self.encoder.eval()  # from construction on, not only after SB3's first train(mode)

    def train(self, mode: bool = True) -> TeamGraphExtractor:
        super().train(mode)
        self.encoder.eval()  # BatchNorm keeps its BC running statistics
        return self

    def forward(self, observations: dict[str, Tensor]) -> Tensor:
        local_map = observations["local_map"]
        active = observations["active"]
        b, n = active.shape
        live = (active > 0.5).reshape(-1)
        maps = local_map.reshape(b * n, *local_map.shape[2:])
        h = maps.new_zeros(b * n, self.features)
        with torch.set_grad_enabled(torch.is_grad_enabled() and not self.freeze_encoder):
            encoded = self.encoder(maps[live])
        h = h.index_put((live.nonzero(as_tuple=True)[0],), encoded)
        edge_index, edge_attr = team_graph(
            active, observations["neighbor_mask"], observations["neighbor_offset"]
        )
        for layer in self.layers:
            h = layer(h, edge_index, edge_attr)
        return torch.cat([h.reshape(b, n * self.features), active], dim=1)


def tanh_mlp(in_features: int, hidden: Sequence[int]) -> nn.Sequential:
    """``Linear -> Tanh`` for each size of ``hidden`` (the critics' trunk)."""
    sizes = [int(in_features), *map(int, hidden)]
    layers: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        layers += [nn.Linear(a, b), nn.Tanh()]
    return nn.Sequential(*layers)


class TeamHeads(nn.Module):
    """SB3's ``mlp_extractor``: the BC action mapper (actor) and a pooled critic.

    Args:
        n_robots: ``N``.
        features: ``F``.
        n_actions: actions per robot (9).
        value_hidden: hidden sizes of the critic MLP (tanh).

    Shapes:
        - **input:** features (B, N·F + N) of :class:`TeamGraphExtractor`
        - **actor latent:** (B, N·n_actions) per-robot logits, finished robots pinned to STOP
        - **critic latent:** (B, value_hidden[-1])
    """

    def __init__(
        self, n_robots: int, features: int, n_actions: int, value_hidden: Sequence[int]
    ) -> None:
        super().__init__()
        if not value_hidden or any(int(h) < 1 for h in value_hidden):
            raise ValueError(f"value_hidden must be positive sizes, got {value_hidden!r}")
        self.n_robots, self.features, self.n_actions = n_robots, features, n_actions
        self.mapper = ActionMapper(features, n_actions)
        self.critic = tanh_mlp(2 * features + 1, value_hidden)
        self.latent_dim_pi = n_robots * n_actions
        self.latent_dim_vf = int(value_hidden[-1])
        pinned = torch.full((n_actions,), torch.finfo(torch.float32).min / 2)
        pinned[STOP_ACTION] = 0.0
        self.register_buffer("finished_logits", pinned, persistent=False)

    def split(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """Per-robot features (B, N, F) and the live mask (B, N) bool."""
        n, f = self.n_robots, self.features
        return features[:, : n * f].reshape(-1, n, f), features[:, n * f :] > 0.5

    def forward_actor(self, features: Tensor) -> Tensor:
        h, live = self.split(features)
        logits = self.mapper(h.reshape(-1, self.features)).reshape(*live.shape, self.n_actions)
        logits = torch.where(live[..., None], logits, self.finished_logits.to(logits.dtype))
        return logits.reshape(live.shape[0], -1)

    def pool(self, h: Tensor, live: Tensor) -> Tensor:
        """Team summary (B, 2F + 1): masked mean and max of ``h`` (B, N, F) over the live
        robots (B, N) bool, and the live fraction (zeros for a team with no live robot)."""
        weight = live.float()[..., None]
        count = weight.sum(dim=1)
        mean = (h * weight).sum(dim=1) / count.clamp(min=1.0)
        peak = torch.where(live[..., None], h, torch.finfo(h.dtype).min).amax(dim=1)
        peak = torch.where(count > 0, peak, torch.zeros_like(peak))
        return torch.cat([mean, peak, count / self.n_robots], dim=1)

    def forward_critic(self, features: Tensor) -> Tensor:
        h, live = self.split(features.detach())
        return self.critic(self.pool(h, live))

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        return self.forward_actor(features), self.forward_critic(features)


class TeamGNNPolicy(ActorCriticPolicy):
    """``ActorCriticPolicy`` for :class:`mrpp_env.MRPPTeamEnv` (see the module docstring).

    Args:
        observation_space, action_space, lr_schedule: as SB3 passes them.
        net_config: :meth:`PolicyNet.config` of the network (weights from
            :func:`load_bc_weights`).
        freeze_encoder: keep the CNN encoder at its BC weights.
        value_hidden: critic MLP sizes.
        **kwargs: other ``ActorCriticPolicy`` arguments (``optimizer_kwargs``, ...);
            ``ortho_init`` is forced off (it would overwrite the BC weights) and the
            features extractor is always shared (the critic reads it through
            ``detach()``).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.MultiDiscrete,
        lr_schedule,
        net_config: dict[str, Any],
        freeze_encoder: bool = True,
        value_hidden: Sequence[int] = (256, 256),
        **kwargs: Any,
    ) -> None:
        n, _, _ = _team_size(observation_space)
        n_actions = int(net_config.get("n_actions", 9))
        if (
            not isinstance(action_space, spaces.MultiDiscrete)
            or list(action_space.nvec) != [n_actions] * n
        ):
            raise ValueError(
                f"action_space must be MultiDiscrete([{n_actions}] * {n}), got {action_space}"
            )
        for forced in ("ortho_init", "share_features_extractor", "features_extractor_class"):
            kwargs.pop(forced, None)
        self.net_config = dict(net_config)
        self.freeze_encoder = bool(freeze_encoder)
        self.value_hidden = tuple(int(h) for h in value_hidden)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            ortho_init=False,
            share_features_extractor=True,
            features_extractor_class=TeamGraphExtractor,
            features_extractor_kwargs={
                "net_config": self.net_config,
                "freeze_encoder": self.freeze_encoder,
            },
            **kwargs,
        )

    def _build_mlp_extractor(self) -> None:
        extractor = self.features_extractor
        self.mlp_extractor = TeamHeads(
            extractor.n_robots,
            extractor.features,
            int(self.action_space.nvec[0]),
            self.value_hidden,
        )

    def _build(self, lr_schedule) -> None:
        super()._build(lr_schedule)
        self.action_net = nn.Identity()  # the mapper already produced the logits
        trainable = [p for p in self.parameters() if p.requires_grad]
        self.optimizer = self.optimizer_class(trainable, lr=lr_schedule(1), **self.optimizer_kwargs)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in ("ortho_init", "features_extractor_class", "features_extractor_kwargs"):
            data.pop(key, None)
        data.update(
            net_config=self.net_config,
            freeze_encoder=self.freeze_encoder,
            value_hidden=self.value_hidden,
        )
        return data


def load_bc_weights(policy: TeamGNNPolicy, state_dict: dict[str, Tensor]) -> None:
    """Copy a :class:`PolicyNet` state dict into the actor (encoder, layers, mapper).

    Raises:
        ValueError: a key is missing or unexpected, or a shape differs.
    """
    parts = {
        "encoder.": policy.features_extractor.encoder,
        "layers.": policy.features_extractor.layers,
        "mapper.": policy.mlp_extractor.mapper,
    }
    unknown = [k for k in state_dict if not any(k.startswith(p) for p in parts)]
    if unknown:
        raise ValueError(f"BC state dict has keys outside encoder/layers/mapper: {unknown[:5]}")
    subs = {}
    for prefix, module in parts.items():  # check every part before changing any
        sub = {k[len(prefix) :]: v for k, v in state_dict.items() if k.startswith(prefix)}
        own = module.state_dict()
        if set(sub) != set(own):
            missing, extra = sorted(set(own) - set(sub)), sorted(set(sub) - set(own))
            raise ValueError(
                f"BC weights do not fit the policy's {prefix[:-1]}: missing {missing[:5]}, "
                f"unexpected {extra[:5]}"
            )
        bad = [k for k in own if tuple(sub[k].shape) != tuple(own[k].shape)]
        if bad:
            k = bad[0]
            raise ValueError(
                f"BC weights do not fit the policy's {prefix[:-1]}: {prefix}{k} has shape "
                f"{tuple(sub[k].shape)}, the policy {tuple(own[k].shape)}"
            )
        subs[prefix] = sub
    for prefix, module in parts.items():
        module.load_state_dict(subs[prefix], strict=True)


def actor_state_dict(policy: TeamGNNPolicy) -> dict[str, Tensor]:
    """The actor's weights as a :class:`PolicyNet` state dict (CPU copies).

    Builds no network, so unlike :func:`export_policy_net` it draws nothing from
    torch's random generator (saving a checkpoint must not change a seeded run).
    """
    state = {
        **{f"encoder.{k}": v for k, v in policy.features_extractor.encoder.state_dict().items()},
        **{f"layers.{k}": v for k, v in policy.features_extractor.layers.state_dict().items()},
        **{f"mapper.{k}": v for k, v in policy.mlp_extractor.mapper.state_dict().items()},
    }
    return {k: v.detach().cpu().clone() for k, v in state.items()}


def export_policy_net(policy: TeamGNNPolicy) -> PolicyNet:
    """The actor as a plain :class:`PolicyNet` on the CPU, in ``eval()`` mode."""
    net = PolicyNet.from_config(policy.net_config)
    net.load_state_dict(actor_state_dict(policy))
    return net.eval()
