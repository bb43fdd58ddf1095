"""Sequential action generation (paper §IV-E) as a wrapper around any :class:`Policy`.

:class:`SafeSequentialPolicy` takes the wrapped policy's ``(9,)`` scores per robot, ranks
the actions (descending score, ties → lowest action index) and walks down that ranking
through three rules, in the paper's order. Each rule replaces the current action by the
*next most probable* action that passes it and every earlier rule. For a probabilistic
policy (logits, log-probabilities) that is literally the next most probable action; for
any other policy it is the next action in the order of its scores — for a one-hot policy
such as the expert, the remaining actions are tied and so are taken in index order
(0, 1, …, 8). Give graded scores (e.g. the cosine to the goal direction) if the fallback
matters. **Stop (action 8) is always safe**, so every robot always gets an action.

Only what the robots sense or communicate is used — no privileged map, no absolute
positions:

1. **Static obstacle avoidance** (``static=True``). The obstacle points are the robot's
   own lidar hits (ray ``k`` at angle ``2·pi·k/R``, range < ``lidar_range``), minus the
   hits on live communicating teammates (points within ``robot_radius + 5 mm`` of a
   ``neighbor_offset``: those are the dynamic rule's business; parked robots are not
   neighbours, so they stay static obstacles). A move ``a`` sweeps the robot centre along
   the segment ``S_a`` from ``0`` to ``l_step·u_a``. It is unsafe if some obstacle point
   ``p`` has ``dist(p, S_a) < min(robot_radius + static_margin, |p|)``: a clearance of
   ``radius + margin`` is required, except that a robot already closer than that to a
   point (physics allows ~1 cm of contact) may still move *away* from it — only moves
   that get closer to it are unsafe, so a robot can always back off.
2. **Dynamic avoidance by index priority** (``dynamic=True``). Robots decide in
   increasing index order (a lower index is a higher priority); a robot learns the
   decided actions of its higher-priority neighbours by communication. With ``o_j`` the
   ``neighbor_offset`` of neighbour ``j`` and ``e = l_step·u`` the moves, both robots are
   assumed to move uniformly over the step, so their separation at time ``t ∈ [0, 1]`` is
   ``o_j + t·(e_j − e_i)``; a neighbour that has not decided yet (lower priority) is
   assumed to stay put (``e_j = 0``). Move ``a`` of robot ``i`` is unsafe if
   ``min_t |o_j + t·(e_j − e_i)| < min(2·robot_radius + dynamic_margin, |o_j|)`` for any
   neighbour ``j`` — the swept version of "its end point comes within ``2r + margin`` of
   ``j``'s decided end point (or current position)", which also catches robots crossing
   mid-step; the ``|o_j|`` term again lets robots already in contact separate. Because
   every robot keeps clear of the *current* positions of the robots that decide after
   it, those can always stop safely, and so the greedy order never runs out of safe
   actions. It can still leave robots *waiting on each other* for ever (a deadlock:
   "Deadlock" in :mod:`mrpp_agents.policies.deadlock`). ``priority="rotate"`` rotates the order by one robot every step
   (at call ``t`` of the episode the robot at position ``t mod n``, from 0, of the ``n``
   live robots in index order decides first, then the rest in index order, wrapping
   round); any order per step
   keeps the safety argument, since it only needs *some* total order in which each
   robot avoids the decided moves before it and the current positions after it.
3. **Local-loop avoidance** (``loops=True``). Each robot dead-reckons its own position
   (odometry of its executed moves, in its own start frame; the commanded move is scaled
   by the distance it actually travelled, read from ``infos[agent]["path_length"]`` when
   present, so a blocked move counts as not moved). It remembers where it was at the
   start of each of the last ``loop_window`` steps. A move whose end point comes within
   ``loop_tolerance`` of one of those positions is a reciprocating motion and is
   replaced by the next best action that passes rules 1–3. Stop is not a loop (it goes
   nowhere), so when no move passes, the robot waits: "unless no alternative is safe"
   never has to keep the looping move, because stop always remains.

**Yielding** (``yield_after=h``, off by default). A robot that *waited* (below) at each
of its last ``h`` steps, and whose policy still wants to move, ranks stop last for this
decision: it takes the best move that passes rules 1–3, in its policy's order, and
stops only when none does. With ``h >= loop_window`` the loop memory of a waiting robot
holds only its current position, so backing away is no longer a loop.

A rule switched off passes every action. :attr:`SafeSequentialPolicy.stats` counts, per
robot decision, how often each rule replaced the action it was handed (rule 1 the
policy's top action, rule 2 rule 1's choice, rule 3 rule 2's choice); ``decisions``
counts robot decisions. :meth:`~SafeSequentialPolicy.reset_stats` zeroes them (and
:attr:`~SafeSequentialPolicy.execution_stats`);
:meth:`~SafeSequentialPolicy.reset` (new episode) clears the odometry but keeps the
counts, so they can accumulate over an evaluation.

Holds and deadlocks: :attr:`SafeSequentialPolicy.execution_stats` and
:meth:`~SafeSequentialPolicy.end_episode` count what the rules cost (moves held although
they were safe in hindsight, moves turned into stop, robots waiting on each other until
the episode ends); every counter and the deadlock definition are in
:mod:`mrpp_agents.policies.deadlock`.

The wrapper's own :meth:`~SafeSequentialPolicy.scores` are the wrapped scores with
every action ranked above the chosen one set to ``-inf``, so ``argmax`` gives the safe
action. Each call is taken to be one executed env step (the odometry advances by the
returned actions); call :meth:`~SafeSequentialPolicy.reset` before every episode (a robot
whose ``path_length`` is 0 also restarts its odometry, so a forgotten reset is harmless).

Limitation: the lidar sees only the first surface along each ray, so an obstacle hidden
right behind a teammate is invisible to rule 1.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Mapping
from typing import Any

import numpy as np

from mrpp_agents.policies.clearance import lidar_clear_moves, origin_to_segments
from mrpp_agents.policies.deadlock import DEADLOCK_COUNTS, HOLD_COUNTS, find_deadlocks
from mrpp_agents.policies.output import PolicyOutputError, policy_label
from mrpp_agents.policies.protocol import N_ACTIONS, STOP_ACTION, Policy, check_scores, ranking
from mrpp_env.config import EnvConfig
from mrpp_env.geometry import ACTION_DIRECTIONS
from mrpp_env.graph import CommGraph

RULES: tuple[str, ...] = ("static", "dynamic", "loops")
"""Names of the three rules, as used in :attr:`SafeSequentialPolicy.stats`."""

PRIORITIES: tuple[str, ...] = ("index", "rotate")
"""Decision orders of rule 2 (``priority``): fixed index order (the paper's) or rotated
by one robot every step."""

_EPS = 1e-6  # metres: float32 observations, exact-contact slack


class SafeSequentialPolicy(Policy):
    """The paper's sequential action generation around ``policy`` (see the module docs).

    Args:
        policy: the wrapped :class:`Policy` (its scores give the ranking).
        config: the env's :class:`~mrpp_env.EnvConfig` (``robot_radius``, ``l_step``,
            ``lidar_range`` are read from it); default ``EnvConfig()``.
        static: enable rule 1 (static obstacles from the lidar).
        dynamic: enable rule 2 (teammates, index priority).
        loops: enable rule 3 (local loops).
        static_margin: metres of clearance to obstacles beyond ``robot_radius``
            (default 0.05).
        dynamic_margin: metres of clearance between robots beyond ``2·robot_radius``
            (default 0.05).
        loop_window: how many past step-start positions each robot remembers (default 4).
        loop_tolerance: metres; a move ending this close to a remembered position is a
            loop (default 0.1).
        deadlock_steps: the shortest wait, in steps up to the episode's end, that counts
            as a deadlock (default 10; :mod:`mrpp_agents.policies.deadlock`).
        priority: rule 2's decision order, ``"index"`` (the paper's, default) or
            ``"rotate"`` (:data:`PRIORITIES`).
        yield_after: None (default, the paper's rule) or ``h >= 1``: a robot that waited
            ``h`` steps in a row takes its best safe move instead of stopping (module
            docs, "Yielding"). Its action is then no longer the top-ranked allowed one,
            so do not train through it (:mod:`mrpp_agents.rl.shield`).

    Attributes:
        stats: ``{"decisions", "static", "dynamic", "loops"}`` counts (see module docs).
        execution_stats: :data:`HOLD_COUNTS` and :data:`DEADLOCK_COUNTS` (module docs,
            "Holds").
        last_fired: per agent of the last call, the rules that replaced its action.
    """

    def __init__(
        self,
        policy: Policy,
        config: EnvConfig | None = None,
        *,
        static: bool = True,
        dynamic: bool = True,
        loops: bool = True,
        static_margin: float = 0.05,
        dynamic_margin: float = 0.05,
        loop_window: int = 4,
        loop_tolerance: float = 0.1,
        deadlock_steps: int = 10,
        priority: str = "index",
        yield_after: int | None = None,
    ) -> None:
        if not isinstance(policy, Policy):
            raise ValueError(
                f"SafeSequentialPolicy wraps a mrpp_agents.policies.protocol.Policy, got {policy!r} "
                "(wrap a plain function with FunctionPolicy)"
            )
        if config is not None and not isinstance(config, EnvConfig):
            raise ValueError(f"config must be an EnvConfig or None, got {config!r}")
        for name, value in (("static_margin", static_margin), ("dynamic_margin", dynamic_margin)):
            if not np.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not np.isfinite(loop_tolerance) or loop_tolerance < 0:
            raise ValueError(f"loop_tolerance must be a finite number >= 0, got {loop_tolerance!r}")
        if isinstance(loop_window, bool) or not isinstance(loop_window, int) or loop_window < 1:
            raise ValueError(f"loop_window must be an int >= 1, got {loop_window!r}")
        if (
            isinstance(deadlock_steps, bool)
            or not isinstance(deadlock_steps, int)
            or deadlock_steps < 1
        ):
            raise ValueError(f"deadlock_steps must be an int >= 1, got {deadlock_steps!r}")
        if priority not in PRIORITIES:
            raise ValueError(f"priority must be one of {PRIORITIES}, got {priority!r}")
        if yield_after is not None and (
            isinstance(yield_after, bool) or not isinstance(yield_after, int) or yield_after < 1
        ):
            raise ValueError(f"yield_after must be None or an int >= 1, got {yield_after!r}")
        self.policy = policy
        self.config = config or EnvConfig()
        self.static = bool(static)
        self.dynamic = bool(dynamic)
        self.loops = bool(loops)
        self.static_margin = float(static_margin)
        self.dynamic_margin = float(dynamic_margin)
        self.loop_window = loop_window
        self.loop_tolerance = float(loop_tolerance)
        self.deadlock_steps = deadlock_steps
        self.priority = priority
        self.yield_after = yield_after
        self._moves = ACTION_DIRECTIONS * self.config.l_step  # (9, 2) metres
        self.stats: dict[str, int] = {}
        self.execution_stats: dict[str, int] = {}
        self.last_fired: dict[str, tuple[str, ...]] = {}
        self._episode: dict[str, int] = dict.fromkeys(("decisions", *HOLD_COUNTS), 0)
        self._waits: list[dict[str, frozenset[str]]] = []
        self._held_free: Counter[str] = Counter()
        self.reset_stats()
        self._odometry: dict[str, np.ndarray] = {}
        self._history: dict[str, deque[np.ndarray]] = {}
        self._pending: dict[str, tuple[int, float | None]] = {}

    def __repr__(self) -> str:
        on = [r for r in RULES if getattr(self, r)]
        extra = "" if self.priority == "index" else f", priority={self.priority!r}"
        if self.yield_after is not None:
            extra += f", yield_after={self.yield_after}"
        return f"SafeSequentialPolicy({self.policy!r}, rules={on}{extra})"

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """New episode: close the running one (:meth:`end_episode`, if it has steps), clear
        every robot's odometry and loop memory; reset the wrapped policy. :attr:`stats`
        and :attr:`execution_stats` are kept (see :meth:`reset_stats`)."""
        if self._waits:
            self.end_episode()
        self._odometry.clear()
        self._history.clear()
        self._pending.clear()
        self.last_fired = {}
        self.policy.reset()

    def reset_stats(self) -> None:
        """Zero :attr:`stats` and :attr:`execution_stats`."""
        self.stats = {"decisions": 0, **dict.fromkeys(RULES, 0)}
        self.execution_stats = dict.fromkeys((*HOLD_COUNTS, *DEADLOCK_COUNTS), 0)

    def end_episode(self) -> dict[str, Any]:
        """Close the running episode: its report, added to :attr:`execution_stats`.

        Call it after the episode's last step (:meth:`reset` calls it for an episode
        left open). The report has the :data:`HOLD_COUNTS` of the episode, ``steps``
        (calls), ``decisions``, ``waiting`` (robot-steps), ``deadlocked_robots``,
        ``deadlock_groups``, ``deadlocked_steps`` and ``deadlocks``: one ``{"robots":
        [agent, ...], "onset": step}`` per group (:func:`find_deadlocks`)."""
        groups = find_deadlocks(self._waits, self.deadlock_steps)
        report: dict[str, Any] = {
            "steps": len(self._waits),
            **self._episode,
            "waiting": sum(len(w) for w in self._waits),
            "deadlocked_robots": sum(len(g.robots) for g in groups),
            "deadlock_groups": len(groups),
            "deadlocked_steps": sum(len(g.robots) * (len(self._waits) - g.onset) for g in groups),
            "deadlocks": [{"robots": list(g.robots), "onset": g.onset} for g in groups],
            "held_free_by_robot": dict(sorted(self._held_free.items())),
            "waiting_by_robot": dict(sorted(Counter(a for w in self._waits for a in w).items())),
        }
        self.execution_stats["episodes"] += 1
        for key in (*HOLD_COUNTS, *DEADLOCK_COUNTS[1:]):
            self.execution_stats[key] += report[key]
        self._episode = dict.fromkeys(("decisions", *HOLD_COUNTS), 0)
        self._waits = []
        self._held_free = Counter()
        return report

    def _restart(self, agent: str) -> None:
        self._odometry[agent] = np.zeros(2)
        self._history[agent] = deque(maxlen=self.loop_window)
        self._pending.pop(agent, None)

    def _advance_odometry(self, observations: Mapping[str, Any], infos: Mapping[str, Any]) -> None:
        """Commit the moves returned by the previous call (the step that was executed)."""
        for agent in list(self._pending):
            if agent not in observations:  # finished robot
                del self._pending[agent]
        for agent in observations:
            travelled = (infos.get(agent) or {}).get("path_length")
            if agent not in self._odometry or travelled == 0.0:
                self._restart(agent)  # new robot, new episode, or never moved yet
            if agent not in self._pending:
                continue
            action, before = self._pending.pop(agent)
            self._history[agent].append(self._odometry[agent].copy())
            scale = 1.0
            if travelled is not None and before is not None and action != STOP_ACTION:
                scale = float(np.clip((travelled - before) / self.config.l_step, 0.0, 1.0))
            self._odometry[agent] = self._odometry[agent] + scale * self._moves[action]

    # ------------------------------------------------------------------ rules
    def static_safe(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Rule 1 for one robot: (9,) bool, True where the move keeps clear of the obstacle
        points of its lidar (stop always True)."""
        mask = np.asarray(obs["neighbor_mask"]) > 0
        mates = np.asarray(obs["neighbor_offset"], dtype=np.float64)[mask]
        return lidar_clear_moves(obs["lidar"], self.config, self.static_margin, exclude=mates)

    def dynamic_conflicts(
        self, obs: Mapping[str, np.ndarray], decided: Mapping[int, int]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Rule 2's test per neighbour: ``(ids, conflict)`` with ``ids`` the (J,) indices of
        the robot's neighbours and ``conflict`` (8, J) bool, True where move ``a`` fails the
        swept test against neighbour ``j`` (``decided`` as in :meth:`dynamic_safe`)."""
        ids = np.flatnonzero(np.asarray(obs["neighbor_mask"]) > 0)
        if not len(ids):
            return ids, np.zeros((STOP_ACTION, 0), dtype=bool)
        cfg = self.config
        offsets = np.asarray(obs["neighbor_offset"], dtype=np.float64)[ids]  # (J, 2)
        their = np.stack([self._moves[decided.get(int(j), STOP_ACTION)] for j in ids])
        limit = (
            np.minimum(2.0 * cfg.robot_radius + self.dynamic_margin, np.hypot(*offsets.T)) - _EPS
        )
        ends = offsets[None] + their[None] - self._moves[:STOP_ACTION, None]  # (8, J, 2)
        return ids, origin_to_segments(offsets[None], ends) < limit

    def dynamic_safe(self, obs: Mapping[str, np.ndarray], decided: Mapping[int, int]) -> np.ndarray:
        """Rule 2 for one robot: (9,) bool, True where the move keeps clear of every
        neighbour; ``decided`` maps the robot indices that already chose (higher
        priority) to their actions, other neighbours are taken as standing still."""
        ok = np.ones(N_ACTIONS, dtype=bool)
        ok[:STOP_ACTION] = ~self.dynamic_conflicts(obs, decided)[1].any(axis=1)
        return ok

    def loop_free(self, agent: str) -> np.ndarray:
        """Rule 3 for one robot: (9,) bool, True where the move does not return within
        ``loop_tolerance`` of a position of the last ``loop_window`` steps (stop True)."""
        ok = np.ones(N_ACTIONS, dtype=bool)
        history = self._history.get(agent)
        if not history:
            return ok
        past = np.stack(list(history))  # (H, 2)
        ends = self._odometry[agent] + self._moves[:STOP_ACTION]  # (8, 2)
        gap = np.hypot(*(ends[:, None, :] - past[None, :, :]).transpose(2, 0, 1))
        ok[:STOP_ACTION] = ~(gap < self.loop_tolerance).any(axis=1)
        return ok

    # ---------------------------------------------------------------- policy
    def scores(
        self,
        observations: Mapping[str, dict],
        graph: CommGraph,
        infos: Mapping[str, dict],
    ) -> dict[str, np.ndarray]:
        """Wrapped scores with every action ranked above the safe choice set to ``-inf``
        (so ``argmax`` is the safe action); advances the odometry by those choices."""
        raw = self.policy.checked_scores(observations, graph, infos)  # names the policy
        index = {a: int(i) for a, i in zip(graph.agents, graph.node_ids)}
        out: dict[str, np.ndarray] = {}
        for agent, (choice, _) in self.choose(observations, infos, raw, index).items():
            scores = raw[agent]
            rank = ranking(scores)
            safe = scores.copy()
            safe[rank[: int(np.flatnonzero(rank == choice)[0])]] = -np.inf
            if safe[choice] == -np.inf:
                safe[choice] = np.finfo(np.float64).min
            out[agent] = safe
        return out

    def choose(
        self,
        observations: Mapping[str, dict],
        infos: Mapping[str, dict],
        scores: Mapping[str, np.ndarray],
        index: Mapping[str, int] | None = None,
    ) -> dict[str, tuple[int, np.ndarray]]:
        """The rules applied to given ``scores`` (one executed env step).

        Advances the odometry by the previous call's choices, then walks the robots in
        priority order (``index[agent]``, default the number after the agent name's last
        ``_``). Returns ``{agent: (action, allowed)}``: the safe action and the (9,) bool
        mask of the actions that pass every enabled rule given the higher-priority
        robots' choices. The action is the highest-ranked allowed one, so with scores
        ``logits + Gumbel noise`` it is a sample of the categorical restricted to
        ``allowed`` (what :mod:`mrpp_agents.rl.shield` trains on).
        """
        self._advance_odometry(observations, infos)
        index = index or {}

        def priority(agent: str) -> int:
            return index.get(agent, int(agent.rsplit("_", 1)[-1]))

        decided: dict[int, int] = {}
        out: dict[str, tuple[int, np.ndarray]] = {}
        seen: dict[str, tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]] = {}
        waiting: dict[str, frozenset[int]] = {}
        self.last_fired = {}
        owner = f"{policy_label(self.policy)} (scores given to SafeSequentialPolicy.choose())"
        order = sorted(observations, key=priority)
        if self.priority == "rotate" and order:
            shift = len(self._waits) % len(order)  # calls so far this episode
            order = order[shift:] + order[:shift]
        for agent in order:
            if agent not in scores:
                raise PolicyOutputError(owner, f"returned no scores for live agent {agent!r}")
            obs = observations[agent]
            rank = ranking(check_scores(agent, scores[agent], owner))
            allowed = np.ones(N_ACTIONS, dtype=bool)
            top = rank
            if (
                self.yield_after is not None
                and top[0] != STOP_ACTION
                and self._waited(agent) >= self.yield_after
            ):
                rank = np.concatenate([rank[rank != STOP_ACTION], [STOP_ACTION]])  # stop last
            choice = int(rank[0])
            fired = []
            clear = None  # rule 1's mask, kept for the hold accounting
            for rule in RULES:
                if not getattr(self, rule):
                    continue
                if rule == "static":
                    clear = self.static_safe(obs)
                    allowed &= clear
                elif rule == "dynamic":
                    allowed &= self.dynamic_safe(obs, decided)
                else:
                    allowed &= self.loop_free(agent)
                if not allowed[choice]:
                    fired.append(rule)
                    self.stats[rule] += 1
                    choice = int(next(a for a in rank if allowed[a]))  # stop always allowed
            self.stats["decisions"] += 1
            self.last_fired[agent] = tuple(fired)
            if choice == STOP_ACTION and top[0] != STOP_ACTION and self.dynamic:
                blockers = self._blockers(obs, decided, top, clear)
                if blockers:
                    waiting[agent] = blockers
            seen[agent] = (top, clear, tuple(fired))
            decided[priority(agent)] = choice
            travelled = (infos.get(agent) or {}).get("path_length")
            self._pending[agent] = (choice, None if travelled is None else float(travelled))
            out[agent] = (choice, allowed)
        self._account(observations, decided, seen, out)
        names = {priority(a): a for a in observations}
        self._waits.append({a: frozenset(names[j] for j in b) for a, b in waiting.items()})
        return out

    # ------------------------------------------------------- hold accounting
    def _waited(self, agent: str) -> int:
        """How many of the last calls in a row ``agent`` waited (:mod:`mrpp_agents.policies.deadlock`)."""
        count = 0
        for step in reversed(self._waits):
            if agent not in step:
                break
            count += 1
        return count

    def _blockers(
        self,
        obs: Mapping[str, np.ndarray],
        decided: Mapping[int, int],
        rank: np.ndarray,
        clear: np.ndarray | None,
    ) -> frozenset[int]:
        """Indices of the neighbours that rule 2 held a stopped robot for: those against
        which some move ranked above stop and clear of rule 1 fails rule 2's test (with the
        decisions known when the robot decided)."""
        above = rank[: int(np.flatnonzero(rank == STOP_ACTION)[0])]
        if clear is not None:
            above = above[clear[above]]
        ids, conflict = self.dynamic_conflicts(obs, decided)
        if not len(above) or not len(ids):
            return frozenset()
        return frozenset(int(j) for j in ids[conflict[above].any(axis=0)])

    def _account(
        self,
        observations: Mapping[str, Any],
        decided: Mapping[int, int],
        seen: Mapping[str, tuple[np.ndarray, np.ndarray | None, tuple[str, ...]]],
        out: Mapping[str, tuple[int, np.ndarray]],
    ) -> None:
        """The hold counters of one step (module docs, "Holds"), once every robot decided."""
        counts = self._episode
        counts["decisions"] += len(seen)
        for agent, (rank, clear, fired) in seen.items():
            top, choice = int(rank[0]), out[agent][0]
            if choice == top:
                continue
            obs = observations[agent]
            if clear is None:
                clear = self.static_safe(obs)
            free = bool(clear[top] and self.dynamic_safe(obs, decided)[top])
            counts["changed"] += 1
            counts["held_free"] += free
            if free:
                self._held_free[agent] += 1
            counts[f"held_free_{fired[0]}"] += free
            if choice == STOP_ACTION:
                counts["stopped"] += 1
                counts["stopped_free"] += free
