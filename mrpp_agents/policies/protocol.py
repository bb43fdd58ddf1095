"""One protocol for every team policy: scores per live robot, act = argmax.

A :class:`Policy` maps the live robots' observations (and the env's ``infos``) to a
``(9,)`` float64 *score* vector per robot — higher is better: logits, log-probabilities,
negative costs, a one-hot label, anything whose order means preference. The executed
action is the argmax (ties go to the lowest action index, ``np.argmax``'s rule). Wrappers
such as :class:`mrpp_agents.policies.safety.SafeSequentialPolicy` use the whole ranking, not
only the top action.

A policy is also a *team policy* in the sense of :mod:`mrpp_env.episode`: calling
``policy(observations, infos)`` builds the communication graph from the observations
and returns ``{agent: action}``, so ``mrpp_env.run_episode(env, policy)`` works.

.. code-block:: python

    import mrpp_env
    from mrpp_agents.policies.protocol import ExpertPolicy, FunctionPolicy

    env = mrpp_env.parallel_env()
    metrics = mrpp_env.run_episode(env, ExpertPolicy(), seed=0)

    toward_goal = FunctionPolicy(lambda obs: mrpp_env.geometry.ACTION_DIRECTIONS @ obs["goal"])

Implementations here:

* :class:`ExpertPolicy` — one-hot scores on ``infos[agent]["expert_action"]``.
* :class:`FunctionPolicy` — a per-robot function ``obs -> (9,) scores`` (robots
  independent; the quickest way to plug in an idea).
* :class:`TeamFunctionPolicy` — a team function ``fn(observations, infos) -> {agent:
  action or (9,) scores}`` (the env's team-policy form, e.g.
  :func:`mrpp_env.episode.expert_policy`), so any such function can be evaluated and
  wrapped by the safety layer.
* :class:`TorchPolicy` — a torch module ``net(local_map, edge_index, edge_attr) ->
  logits`` over the team graph (torch imported lazily).
* :class:`NoCommunication` — any policy with every communication link removed from the
  graph it is given (the edge-drop ablation: what a GNN does when it hears nobody).

``Policy.uses_expert_labels`` tells an evaluation whether the env must compute the
expert's labels into ``infos`` (they cost about a third of an env step): True for
:class:`ExpertPolicy`, inherited by wrappers that keep the wrapped policy in
``.policy`` (such as :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy`), False otherwise.

Agent names are ``robot_0 … robot_{N-1}`` (the env's ``possible_agents``); ``N`` is read
from the length of an observation's ``neighbor_mask``.

What a policy returns is checked where it returns it (:mod:`mrpp_agents.policies.output`):
:meth:`Policy.checked_scores` is how :meth:`Policy.act` and every wrapper here and in
:mod:`mrpp_agents.policies.safety` read a policy's scores, and a team function's return is checked
by :class:`TeamFunctionPolicy`. A bad return (not a dict, a live agent missing, an
unknown agent such as ``"robot_99"``, wrong-shaped or NaN / ``+inf`` / all ``-inf``
scores, an action outside ``0..8``) is a
:class:`~mrpp_agents.policies.output.PolicyOutputError` naming the policy, the method and
the agent and value.
"""

from __future__ import annotations

import abc
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from mrpp_agents.policies.output import (
    N_ACTIONS,
    PolicyOutputError,
    check_output,
    check_scores,
    policy_label,
)
from mrpp_env.graph import CommGraph, graph_from_observations

__all__ = [
    "N_ACTIONS",
    "STOP_ACTION",
    "ExpertPolicy",
    "FunctionPolicy",
    "NoCommunication",
    "Policy",
    "PolicyOutputError",
    "TeamFunctionPolicy",
    "TorchPolicy",
    "check_scores",
    "possible_agents_from_observations",
    "ranking",
]

STOP_ACTION: int = 8


def possible_agents_from_observations(observations: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """``["robot_0", …, "robot_{N-1}"]`` with ``N = len(neighbor_mask)`` of any observation."""
    if not observations:
        return []
    first = next(iter(observations.values()))
    n = int(np.asarray(first["neighbor_mask"]).shape[0])
    return [f"robot_{i}" for i in range(n)]


def ranking(scores: np.ndarray) -> np.ndarray:
    """Actions from most to least preferred: descending score, ties → lowest index.

    Args:
        scores: (9,) float scores.

    Returns:
        (9,) int64 action indices; ``ranking(s)[0] == np.argmax(s)``.
    """
    return np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable").astype(np.int64)


class Policy(abc.ABC):
    """Team policy: scores for every live robot; act = argmax; callable as
    ``policy(observations, infos)`` so ``mrpp_env.run_episode(env, policy)`` works.

    Subclasses implement :meth:`scores`; override :meth:`reset` if they keep state
    across steps (call it before each episode: ``run_episode`` does not).
    """

    def reset(self) -> None:  # noqa: B027 - an optional hook, deliberately a no-op
        """Start a new episode (default: nothing to reset)."""

    @property
    def uses_expert_labels(self) -> bool:
        """Whether :meth:`scores` reads ``infos[agent]["expert_action"]`` (default: that
        of the wrapped ``self.policy`` if there is one, else False)."""
        inner = getattr(self, "policy", None)
        return isinstance(inner, Policy) and inner.uses_expert_labels

    @abc.abstractmethod
    def scores(
        self,
        observations: Mapping[str, dict],
        graph: CommGraph,
        infos: Mapping[str, dict],
    ) -> dict[str, np.ndarray]:
        """(9,) float64 preference per live agent (higher = better; e.g. logits).

        Args:
            observations: per live agent, the env's observation dict (see
                :mod:`mrpp_env.observation`).
            graph: the communication graph of those agents (node ``k`` is
                ``graph.agents[k]``, in increasing robot index).
            infos: per live agent, the env's info dict.

        Returns:
            ``{agent: (9,) float64}`` for every agent in ``observations`` (read through
            :meth:`checked_scores`, which holds it to that).
        """

    def checked_scores(
        self,
        observations: Mapping[str, dict],
        graph: CommGraph,
        infos: Mapping[str, dict],
    ) -> dict[str, np.ndarray]:
        """:meth:`scores`, checked (:func:`~mrpp_agents.policies.output.check_output`): a
        (9,) float64 copy per live agent, in the observations' order.

        Raises:
            PolicyOutputError: the return is not such a dict (the message names
                ``Class.scores()``, the agent and the value).
        """
        out = self.scores(observations, graph, infos)
        return check_output(out, observations, f"{policy_label(self)}.scores()")

    def act(
        self,
        observations: Mapping[str, dict],
        graph: CommGraph,
        infos: Mapping[str, dict],
    ) -> dict[str, int]:
        """``{agent: argmax of its scores}`` (ties → lowest action index)."""
        scores = self.checked_scores(observations, graph, infos)
        return {a: int(np.argmax(s)) for a, s in scores.items()}

    def __call__(
        self, observations: Mapping[str, dict], infos: Mapping[str, dict]
    ) -> dict[str, int]:
        """Team-policy form: builds the graph from the observations, then :meth:`act`."""
        if not observations:
            return {}
        graph = graph_from_observations(
            observations, possible_agents_from_observations(observations)
        )
        return self.act(observations, graph, infos)


class ExpertPolicy(Policy):
    """One-hot scores on the env's expert label ``infos[agent]["expert_action"]``.

    Needs the env's ``expert_labels=True`` (the default). The expert is privileged (it
    plans on the global map); use it as the reference row, or as a teacher.
    """

    uses_expert_labels = True  # type: ignore[assignment]  # a constant, not a property

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        out = {}
        for agent in observations:
            info = infos.get(agent, {})
            if "expert_action" not in info:
                raise ValueError(
                    f"ExpertPolicy needs infos[{agent!r}]['expert_action']: create the env "
                    "with expert_labels=True (the default) and pass its infos"
                )
            label = info["expert_action"]
            if isinstance(label, bool) or not isinstance(label, (int, np.integer)):
                raise ValueError(f"expert_action of {agent!r} is not an integer: {label!r}")
            if not 0 <= int(label) < N_ACTIONS:
                raise ValueError(
                    f"expert_action of {agent!r} is {label!r}, outside 0..{N_ACTIONS - 1}"
                )
            one_hot = np.zeros(N_ACTIONS, dtype=np.float64)
            one_hot[int(label)] = 1.0
            out[agent] = one_hot
        return out


class FunctionPolicy(Policy):
    """Wrap a per-robot function ``fn(obs) -> (9,) scores``; robots act independently.

    Args:
        fn: called with one robot's observation dict (keys ``local_map`` (C, d, d),
            ``lidar`` (R,), ``goal`` (2,), ``neighbor_mask`` (N,), ``neighbor_offset``
            (N, 2); float32, metres, world-aligned); returns 9 scores (any array-like).
        name: shown in ``repr``.
    """

    def __init__(self, fn: Callable[[Mapping[str, np.ndarray]], Any], name: str | None = None):
        if not callable(fn):
            raise ValueError(f"FunctionPolicy needs a callable, got {fn!r}")
        self.fn = fn
        self.name = name or getattr(fn, "__name__", type(fn).__name__)

    def __repr__(self) -> str:
        return f"FunctionPolicy({self.name})"

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        owner = f"per-robot function {self.name!r} of FunctionPolicy"
        return {a: check_scores(a, self.fn(obs), owner) for a, obs in observations.items()}


class TeamFunctionPolicy(Policy):
    """Wrap a team function ``fn(observations, infos) -> {agent: action or scores}``.

    The env's team-policy form (:data:`mrpp_env.episode.TeamPolicy`): ``fn`` gets the live
    agents' observations and infos and returns, per live agent, either an action (an
    integer 0..8) or ``(9,)`` scores. An action ``a`` becomes one-hot scores on ``a``, so
    under :class:`~mrpp_agents.policies.safety.SafeSequentialPolicy` a replaced action falls back
    in action-index order, as for the expert; return graded scores if the fallback
    matters. The return is checked (:mod:`mrpp_agents.policies.output`): a missing live
    agent, an unknown one (``"robot_99"``), a bool, a float or an out-of-range action, or
    bad scores raise :class:`~mrpp_agents.policies.output.PolicyOutputError` naming
    ``team function 'NAME'``, the agent and the value; an entry for a robot that
    finished is ignored, as the env ignores it.

    Args:
        fn: the team function. If it has a ``reset()`` method it is called by
            :meth:`reset`; a truthy ``fn.uses_expert_labels`` attribute (or ``fn`` being
            :func:`mrpp_env.episode.expert_policy`) makes :attr:`uses_expert_labels` True.
        name: shown in ``repr`` (default: the function's name).
    """

    def __init__(self, fn: Callable[[Mapping[str, Any], Mapping[str, Any]], Any], name=None):
        if not callable(fn):
            raise ValueError(f"TeamFunctionPolicy needs a callable, got {fn!r}")
        self.fn = fn
        self.name = name or getattr(fn, "__name__", type(fn).__name__)

    def __repr__(self) -> str:
        return f"TeamFunctionPolicy({self.name})"

    @property
    def uses_expert_labels(self) -> bool:  # type: ignore[override]
        from mrpp_env.episode import expert_policy

        return self.fn is expert_policy or bool(getattr(self.fn, "uses_expert_labels", False))

    def reset(self) -> None:
        hook = getattr(self.fn, "reset", None)
        if callable(hook):
            hook()

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        """The team function's return, checked (kind ``"either"`` of
        :func:`~mrpp_agents.policies.output.check_output`): an action becomes one-hot
        scores on it."""
        out = self.fn(observations, infos)
        return check_output(out, observations, f"team function {self.name!r}", "either")


class TorchPolicy(Policy):
    """Wrap a torch module over the team graph.

    ``net(local_map, edge_index, edge_attr) -> logits`` with

    * ``local_map``: (n, C, d, d) float32, the live robots' local maps stacked in graph
      node order (``graph.agents``);
    * ``edge_index``: (2, E) int64, ``graph.edge_index`` (row 0 source j, row 1 target i);
    * ``edge_attr``: (E, 2) float32, ``graph.edge_attr`` = ``(r_ij [m], theta_ij [rad])``;
    * ``logits``: (n, 9), any float dtype.

    The module runs in eval mode under ``torch.no_grad()`` on ``device``; a module
    found in train mode is switched to eval for the call and back afterwards (a module
    already in eval mode, the usual case, is left alone: toggling the mode of every
    submodule each step cost ~2 ms per team step). Scores are the logits as float64
    numpy.

    Args:
        net: the ``torch.nn.Module``.
        device: where inputs are placed (``"cpu"``, ``"cuda"``, a ``torch.device``); the
            module is moved there once, at construction.
        env_overrides: :class:`~mrpp_env.EnvConfig` fields the network's observations
            need (a run trained with the own-trail channel: ``{"trail_length": T}``,
            with the obstacle memory ``{"memory_scale": S}``, from its
            ``config.json``); an evaluation builds its env with them
            (:func:`mrpp_agents.evaluation.worlds.policy_env_config`). Default none.
    """

    def __init__(self, net, device: Any = "cpu", env_overrides: Mapping[str, Any] | None = None):
        torch = _import_torch()
        if not isinstance(net, torch.nn.Module):
            raise ValueError(f"TorchPolicy needs a torch.nn.Module, got {type(net).__name__}")
        self.device = torch.device(device)
        self.net = net.to(self.device)
        self.env_overrides: dict[str, Any] = dict(env_overrides or {})

    def logits(self, observations, graph: CommGraph) -> np.ndarray:
        """(n, 9) float64 logits of ``graph.agents`` in node order."""
        torch = _import_torch()
        n = graph.num_nodes
        if n == 0:
            return np.zeros((0, N_ACTIONS))
        maps = np.stack([np.asarray(observations[a]["local_map"]) for a in graph.agents])
        local_map = torch.as_tensor(maps, dtype=torch.float32, device=self.device)
        edge_index = torch.as_tensor(graph.edge_index, dtype=torch.int64, device=self.device)
        edge_attr = torch.as_tensor(graph.edge_attr, dtype=torch.float32, device=self.device)
        was_training = self.net.training
        if was_training:
            self.net.eval()
        try:
            with torch.no_grad():
                out = self.net(local_map, edge_index, edge_attr)
        finally:
            if was_training:
                self.net.train(True)
        out = out.detach().to("cpu", torch.float64).numpy()
        if out.shape != (n, N_ACTIONS):
            raise ValueError(
                f"{type(self.net).__name__} returned logits of shape {tuple(out.shape)}, "
                f"expected ({n}, {N_ACTIONS})"
            )
        return out

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        logits = self.logits(observations, graph)
        return {a: logits[k].copy() for k, a in enumerate(graph.agents)}


class NoCommunication(Policy):
    """``policy`` run on the communication graph with every edge removed.

    Only the graph handed to ``policy.scores`` loses its edges: the observations (and so
    the safety layer around it, which reads teammates' offsets from them) are unchanged.
    For a GNN this is the edge-drop ablation (each robot decides from its own local map);
    a CNN or a rule is unaffected.
    """

    def __init__(self, policy: Policy) -> None:
        if not isinstance(policy, Policy):
            raise ValueError(f"NoCommunication needs a Policy, got {type(policy).__name__}")
        self.policy = policy

    def __repr__(self) -> str:
        return f"NoCommunication({self.policy!r})"

    def reset(self) -> None:
        self.policy.reset()

    def scores(self, observations, graph, infos) -> dict[str, np.ndarray]:
        alone = CommGraph(
            agents=graph.agents,
            node_ids=graph.node_ids,
            edge_index=np.zeros((2, 0), dtype=np.int64),
            edge_attr=np.zeros((0, 2), dtype=np.float32),
        )
        return self.policy.checked_scores(observations, alone, infos)


def _import_torch():
    try:
        import torch
    except ImportError as err:  # pragma: no cover - depends on the machine
        raise ImportError(
            "TorchPolicy needs torch: pip install 'mrpp-geognn[agents]' "
            "(CPU-only: pip install torch --index-url https://download.pytorch.org/whl/cpu)"
        ) from err
    return torch
