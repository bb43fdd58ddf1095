"""Holds and deadlocks of the safe sequential execution
(:class:`mrpp_agents.policies.safety.SafeSequentialPolicy`): what its counters mean, and
the deadlock detector.

Holds
    :attr:`~mrpp_agents.policies.safety.SafeSequentialPolicy.execution_stats` adds, over the calls since
    :meth:`~mrpp_agents.policies.safety.SafeSequentialPolicy.reset_stats`, what the rules cost. Once every robot of
    a step has decided, each robot whose executed action differs from its policy's top
    action (``changed``) is re-checked in hindsight: its top action against rule 1's
    lidar test and rule 2's swept test with the *final* moves of all its neighbours,
    higher and lower priority (a lower-priority neighbour that moved away is no longer
    in the way). ``held_free`` counts the changed decisions whose top action passed both
    — the execution held a robot whose move was collision-free —, split by the rule
    that rejected the top action (``held_free_static`` is 0 by construction: rule 1 is
    its own hindsight test; ``held_free_dynamic``: rule 2's "undecided neighbours stand
    still" was too cautious; ``held_free_loops``: a safe move refused as a loop).
    ``stopped`` counts the decisions that turned a move into stop, ``stopped_free`` those
    of them whose move was safe in hindsight. Per episode (:meth:`~mrpp_agents.policies.safety.SafeSequentialPolicy.end_episode`; the
    evaluation puts its report into each map's record): the same counts, ``waiting``
    (robot-steps of waiting, below), ``deadlocked_robots``, ``deadlock_groups`` and
    ``deadlocked_steps`` (robot-steps from each group's onset to the episode's end),
    per-robot ``held_free_by_robot`` / ``waiting_by_robot``, and the groups; the
    ``episodes`` counter counts the closed episodes.
Deadlock
    A robot *waits* at a step when its policy's top action is a move, its executed
    action is stop, and rule 2 held it: some move ranked above stop by its policy and
    clear of rule 1 fails rule 2's test against some neighbour, given the decisions
    known when it decided. Those neighbours are its *blockers* at that step. With
    ``h = deadlock_steps`` (default 10), the *deadlocked* robots of an episode are the
    largest set ``D`` such that every member waited at each of the episode's last ``h``
    steps and all its blockers at those steps are in ``D``
    (:func:`find_deadlocks`): robots that wait on each other, and on nothing else, until
    the episode ends (it ended by truncation: they were still live). Every member has a
    blocker in ``D``, so ``D`` holds a cycle of the blocked-by relation. A *group* is a
    connected component of that relation inside ``D``; its *onset* is the first step
    from which all its members waited, held only by members, until the end. A robot held
    by a teammate that does not wait (its policy stops it, or it is parked at its goal
    and so a static obstacle) is not deadlocked: that is a stall, not mutual waiting.

    Under index priority a deadlock needs robots whose every escape move (side step,
    back-off) ranks below stop in their policy or is blocked: e.g. two robots meeting
    head-on in a corridor one robot wide, each blocked by the other's *current* position
    — no priority order resolves that (the robot deciding first always sees the other
    standing), so ``priority="rotate"`` does not remove deadlocks. ``yield_after``
    does: after ``h`` waits every member of a group takes its best safe move, so a group
    can only stay waiting if all its members are boxed in (every move blocked by
    obstacles, teammates or, for ``h < loop_window``, the loop rule) at each of its
    yield steps. What it does not prevent is a *livelock*: robots that yield, meet again
    and yield again; the detector does not count those (they do not wait at every step).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

__all__ = ["DEADLOCK_COUNTS", "HOLD_COUNTS", "Deadlock", "find_deadlocks"]

HOLD_COUNTS: tuple[str, ...] = (
    "changed",
    "held_free",
    *(f"held_free_{rule}" for rule in ("static", "dynamic", "loops")),
    "stopped",
    "stopped_free",
)
"""Per-decision hold counters of :attr:`~mrpp_agents.policies.safety.SafeSequentialPolicy.execution_stats` (module docs)."""

DEADLOCK_COUNTS: tuple[str, ...] = (
    "episodes",
    "waiting",
    "deadlocked_robots",
    "deadlock_groups",
    "deadlocked_steps",
)
"""Per-episode counters of :attr:`~mrpp_agents.policies.safety.SafeSequentialPolicy.execution_stats` (module docs)."""


@dataclass(frozen=True)
class Deadlock:
    """A group of robots that waited on each other until the episode ended.

    Attributes:
        robots: the group's agents, sorted by name.
        onset: the first step (0-based call of the episode) from which every member
            waited at every step, held only by members.
    """

    robots: tuple[str, ...]
    onset: int


def find_deadlocks(waits: Sequence[Mapping[str, frozenset[str]]], steps: int) -> list[Deadlock]:
    """The deadlocked groups of an episode (module docs, "Deadlock").

    Args:
        waits: per step of the episode, in order, ``{agent: blockers}`` for every robot
            that *waited* at that step (blockers: the agents rule 2 held it for).
        steps: the shortest wait that counts (``deadlock_steps``).

    Returns:
        The groups (connected components of the blocked-by relation inside the
        deadlocked set), ordered by their first robot.
    """
    if steps < 1:
        raise ValueError(f"find_deadlocks.steps must be >= 1, got {steps!r}")
    if len(waits) < steps:
        return []
    window = waits[-steps:]
    members = set(window[0]).intersection(*window[1:])
    while True:  # greatest set closed under blocked-by over the window
        keep = {a for a in members if all(w[a] <= members for w in window)}
        if keep == members:
            break
        members = keep
    groups: list[Deadlock] = []
    left = set(members)
    while left:
        group, todo = set(), [min(left)]
        while todo:  # connected component (blocked-by taken both ways)
            a = todo.pop()
            if a in group:
                continue
            group.add(a)
            todo += [b for w in window for b in w[a]]
            todo += [b for b in left if any(a in w[b] for w in window)]
        left -= group
        onset = len(waits) - steps
        while onset > 0 and all(
            a in waits[onset - 1] and waits[onset - 1][a] <= group for a in group
        ):
            onset -= 1
        groups.append(Deadlock(tuple(sorted(group)), onset))
    return groups
