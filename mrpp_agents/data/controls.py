r"""The shuffled-neighbour control of the communication experiments (issue 28, control
(a)): every message a robot receives comes from a robot of *another* team snapshot of
the batch, while the edges, their geometry and the receivers stay those of its own team.

Every interaction layer computes ``receive(h, send(h)[src], edge_attr, dst)``
(:class:`mrpp_agents.nn.interaction.InteractionLayer`), so the control only remaps the
source row of ``edge_index``; the network is untouched and runs as in training.

* :func:`shuffled_senders` — the remap of ``edge_index`` (pure; the definition);
* :func:`shuffled_batch` — a :class:`TeamBatch` with its senders remapped;
* :func:`shuffled_batches` — the batches of a run under the control: a batch that cannot
  be remapped without a leak (too few teams or worlds) is folded into its neighbour;
* :func:`check_shufflable` — the configuration-time check of a split (its worlds).

Why here (``mrpp_agents.data``) and not in ``mrpp_agents.nn``: the remap is a statement
about the flat batch layout of :mod:`mrpp_agents.data.batching` (team index, world per
team), and an experiment on the data the network sees; the network layer stays free of
experiment switches. :mod:`mrpp_agents.bc.steps` applies it (``TrainConfig.neighbours``).

Open loop only: in closed loop a robot's neighbours are whoever the env puts in range, so
a network trained under the control is refused as a closed-loop policy
(:func:`mrpp_agents.policies.registry.load_policy`).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import replace

import torch

from mrpp_agents.data.batching import TeamBatch, concat_batches

__all__ = [
    "can_shuffle",
    "check_shufflable",
    "leak_free_cycle",
    "shuffled_batch",
    "shuffled_batches",
    "shuffled_senders",
]


def _leak_free(order: list[int], worlds: list[int], hops: int) -> bool:
    """No team of the cycle ``order`` is within ``hops`` steps after one of its world."""
    b = len(order)
    return all(
        worlds[order[k]] != worlds[order[(k + d) % b]] for k in range(b) for d in range(1, hops + 1)
    )


def leak_free_cycle(worlds: list[int], hops: int) -> list[int] | None:
    """A cyclic order of B teams (positions ``0..B-1`` of ``worlds``, the world of each)
    in which no team is followed within ``hops`` steps by a team of its own world, or
    None when there is none: a world with ``c`` teams needs ``c * (hops + 1) <= B``
    (its teams are ``hops + 1`` apart), and that is enough.

    The identity order ``0..B-1`` when it qualifies (then the donor of team t is team
    ``t + 1 mod B``). Otherwise an interleaving: the teams grouped by world (the most
    frequent worlds first, teams in index order) fill the columns of a grid of
    ``c_max`` rows top to bottom, and the rows are read one after the other. Each row
    holds a world at most once, and two teams of one world are at least
    ``floor(B / c_max) >= hops + 1`` apart. The result is verified all the same.
    """
    b = len(worlds)
    if b < hops + 1:
        return None
    identity = list(range(b))
    if _leak_free(identity, worlds, hops):
        return identity
    groups: dict[int, list[int]] = {}
    for team, world in enumerate(worlds):
        groups.setdefault(world, []).append(team)
    rows = max(len(g) for g in groups.values())
    if rows * (hops + 1) > b:
        return None
    ranked = sorted(groups.values(), key=lambda g: (-len(g), g[0]))
    grouped = [team for group in ranked for team in group]
    order = [grouped[i] for row in range(rows) for i in range(row, b, rows)]
    return order if _leak_free(order, worlds, hops) else None


def shuffled_senders(
    edge_index: torch.Tensor,
    team: torch.Tensor,
    hops: int,
    worlds: torch.Tensor | None = None,
) -> torch.Tensor:
    r"""``edge_index`` with every sender replaced by a robot of another team snapshot.

    The teams of the batch (the distinct values of ``team``; B of them) are put in a
    cycle :math:`t_0 \to t_1 \to \dots \to t_{B-1} \to t_0`. A sender ``j`` of team
    :math:`t_k` with in-team index ``r`` (its rank among the team's nodes) becomes the
    node of the next team :math:`t_{k+1 \bmod B}` with in-team index
    :math:`r \bmod n_{t_{k+1}}`. Without ``worlds`` the cycle is team index order, so team
    t's senders come from team ``(t + 1) mod B``; with ``worlds`` it is
    :func:`leak_free_cycle` of the teams' worlds (the same order whenever that one
    qualifies).

    **No leak.** After one layer a robot of team t holds its own features and the
    donor team's; after ``hops`` layers, features of the ``hops`` teams that follow t in
    the cycle, never those of t's other robots, as long as none of them is t itself:
    B >= hops + 1. With ``worlds``, none of them is a snapshot of t's world either
    (data sets hold several snapshots per world, consecutive in a split).

    **Kept:** the receivers (``edge_index[1]``, unchanged), the edge count and order,
    the edges' geometry (``edge_attr`` is not touched: pass the batch's own), each
    receiver's in-degree, and the senders' feature statistics (every message is a real
    robot's, of a real snapshot of the same split). **Removed:** every piece of
    information about this world that a neighbour could carry.

    Args:
        edge_index: (2, E) int64, row 0 senders j, row 1 receivers i (flat batch node
            indices in ``[0, n)``); an edge must join two robots of one team.
        team: (n,) int64 team of each node (:attr:`TeamBatch.batch`).
        hops: interaction layers of the network (>= 1).
        worlds: optional (T,) int64 world of each team id (:attr:`TeamBatch.worlds`,
            ``T > team.max()``).

    Returns:
        (2, E) int64: the remapped senders, the same receivers.

    Raises:
        ValueError: the batch has fewer than ``hops + 1`` teams (its team count and
            ``hops`` named), or no cycle of its worlds is leak-free, or an edge joins two
            teams, or bad shapes.
    """
    if isinstance(hops, bool) or not isinstance(hops, int) or hops < 1:
        raise ValueError(f"shuffled_senders: hops must be an integer >= 1, got {hops!r}")
    if edge_index.dim() != 2 or edge_index.shape[0] != 2 or team.dim() != 1:
        raise ValueError(
            f"shuffled_senders: edge_index must be (2, E) and team (n,), got "
            f"{tuple(edge_index.shape)} and {tuple(team.shape)}"
        )
    n = team.shape[0]
    src, dst = edge_index[0], edge_index[1]
    if edge_index.numel() and (int(edge_index.min()) < 0 or int(edge_index.max()) >= n):
        raise ValueError(f"shuffled_senders: edge_index holds nodes outside [0, {n})")
    if not torch.equal(team[src], team[dst]):
        raise ValueError("shuffled_senders: an edge joins two teams (edges must stay in-team)")
    ids, compact, counts = torch.unique(team, return_inverse=True, return_counts=True)
    b = len(ids)
    if b < hops + 1:
        raise ValueError(
            f"shuffled_senders: the batch has {b} team(s), fewer than hops + 1 = {hops + 1} "
            f"(hops={hops}): team t's own robots would reach it back after {b} hop(s)"
        )
    if worlds is None:
        order = list(range(b))
    else:
        team_worlds = worlds[ids].tolist()
        cycle = leak_free_cycle(team_worlds, hops)
        if cycle is None:
            most = max(team_worlds.count(w) for w in set(team_worlds))
            raise ValueError(
                f"shuffled_senders: no leak-free cycle of {b} teams from "
                f"{len(set(team_worlds))} world(s) with hops={hops} (one world has {most} "
                f"teams; each needs {hops + 1} slots of the {b})"
            )
        order = cycle
    order_t = torch.tensor(order, dtype=torch.int64, device=team.device)
    donor = torch.empty_like(order_t)
    donor[order_t] = torch.roll(order_t, -1)  # the team after each one in the cycle
    nodes = torch.argsort(compact, stable=True)  # nodes grouped by team, in index order
    start = torch.cumsum(counts, 0) - counts
    rank = torch.empty_like(compact)
    rank[nodes] = torch.arange(n, device=team.device) - start[compact[nodes]]
    to = donor[compact[src]]
    new_src = nodes[start[to] + rank[src] % counts[to]]
    return torch.stack([new_src, dst])


def shuffled_batch(batch: TeamBatch, hops: int) -> TeamBatch:
    """``batch`` with :func:`shuffled_senders` of its edges (world-aware); the other
    fields are the batch's own."""
    edge_index = shuffled_senders(batch.edge_index, batch.batch, hops, batch.worlds)
    return replace(batch, edge_index=edge_index)


def can_shuffle(batch: TeamBatch, hops: int) -> bool:
    """Whether :func:`shuffled_batch` accepts ``batch``: a leak-free cycle of its teams'
    worlds exists (teams without robots do not count)."""
    present = torch.unique(batch.batch)
    return leak_free_cycle(batch.worlds[present].tolist(), hops) is not None


def shuffled_batches(batches: Iterable[TeamBatch], hops: int) -> Iterator[TeamBatch]:
    """The batches of a run under the control, each :func:`shuffled_batch`.

    A batch that cannot be remapped leak-free (fewer than ``hops + 1`` teams, as a
    split's short last batch may be, or too few worlds) is concatenated with the next
    one (:func:`~mrpp_agents.data.batching.concat_batches`), or, at the end, with the
    previous one; the metrics of a split are sums over its robots, which folding does
    not change. Every team of ``batches`` is in exactly one output batch.

    Raises:
        ValueError: the whole stream cannot be remapped leak-free.
    """
    pending: TeamBatch | None = None
    pending_ok = False
    for batch in batches:
        ok = can_shuffle(batch, hops)
        if pending is None:
            pending, pending_ok = batch, ok
        elif pending_ok and ok:
            yield shuffled_batch(pending, hops)
            pending = batch
        else:
            pending = concat_batches([pending, batch])
            pending_ok = can_shuffle(pending, hops)
    if pending is not None:
        yield shuffled_batch(pending, hops)  # raises when even the whole stream cannot


def check_shufflable(dataset, hops: int) -> None:
    """Configuration-time check of a split for the control (a
    :class:`~mrpp_agents.data.loading.TeamSnapshotDataset`): at least ``hops + 1``
    snapshots, and, where the manifest lists each shard's worlds, at least ``hops + 1``
    worlds (a cycle needs that many; snapshots of one world never exchange messages).

    Raises:
        ValueError: naming the split, its snapshot or world count and ``hops``.
    """
    split = getattr(dataset, "split", "?")
    if len(dataset) < hops + 1:
        raise ValueError(
            f"neighbours='shuffled' with hops={hops} needs >= {hops + 1} team snapshots per "
            f"split; the {split} split has {len(dataset)}"
        )
    entries = getattr(dataset, "entries", None) or []
    if entries and all("worlds" in e for e in entries):
        worlds = {int(w) for e in entries for w in e["worlds"]}
        if len(worlds) < hops + 1:
            raise ValueError(
                f"neighbours='shuffled' with hops={hops} needs >= {hops + 1} worlds per "
                f"split (a sender must come from another world); the {split} split has "
                f"{len(worlds)}"
            )
