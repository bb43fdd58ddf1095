"""Team samples and their flat batches: :class:`TeamSample` (one team snapshot as
tensors), :class:`TeamBatch` (B of them as one graph) and :func:`collate_teams` (the
``DataLoader`` collation); :func:`concat_batches` joins batches. Reading them from a data set: :mod:`mrpp_agents.data.loading`.

Batch layout: FLAT (graph-library style), not padded
    A batch of B teams with K_b robots and E_b edges each is stored as ONE graph of
    ``num_nodes = sum K_b`` nodes and ``num_edges = sum E_b`` edges, as
    torch_geometric's ``Batch``:

    =================  =====================  ===========================================
    field              shape                  meaning
    =================  =====================  ===========================================
    node tensors       (sum K, ...)           teams' robots concatenated in team order
    ``edge_index``     (2, sum E) int64       team b's node-local edges + ``ptr[b]``;
                                              row 0 source j, row 1 target i
    ``edge_attr``      (sum E, 2) float32     (r_ij metres, theta_ij radians)
    ``batch``          (sum K,) int64         team index (0..B-1) of each node
    ``ptr``            (B+1,) int64           node offsets: team b is nodes
                                              ``ptr[b]:ptr[b+1]``
    ``edge_ptr``       (B+1,) int64           edge offsets, likewise
    =================  =====================  ===========================================

    Why flat: teams have different sizes (robots that finished are parked in rollout
    data sets) and very different edge counts, so padding to (B, K_max, ...) with a
    (B, K_max, K_max) adjacency would waste memory and need masks in every layer. The
    teams of a batch are *disjoint* subgraphs of one big graph (no edge ever joins two
    teams, since edges are offset by their own team's ``ptr``), so a GNN layer is a
    single gather / ``index_add_`` (scatter) over ``edge_index``, e.g. mean
    aggregation::

        src, dst = batch.edge_index
        msg = h[src]                                         # (E, F)
        agg = torch.zeros_like(h).index_add_(0, dst, msg)    # (sum K, F)
        deg = torch.zeros(len(h)).index_add_(0, dst, torch.ones(len(dst)))
        agg = agg / deg.clamp(min=1)[:, None]                # isolated robots: 0

    and per-robot outputs line up with ``labels`` (sum K,) for cross-entropy. The CNN
    encoder runs on ``local_map`` (sum K, C, d, d) as one image batch (``C`` = the data
    set's ``EnvConfig.map_channels``: 3, +1 with the own trail, +1 with the obstacle
    memory).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
import torch

from mrpp_env.datasets.reader import Snapshot

__all__ = ["NODE_FIELDS", "TeamBatch", "TeamSample", "collate_teams", "concat_batches"]

# Per-node tensors: stacked / concatenated along dim 0 (one row per live robot).
NODE_FIELDS: tuple[str, ...] = (
    "robot_ids",
    "local_map",
    "lidar",
    "goal",
    "neighbor_mask",
    "neighbor_offset",
    "labels",
    "distance",
    "costs",
)


@dataclass(frozen=True)
class TeamSample:
    """One team snapshot (K live robots of N, R lidar rays, E directed edges).

    Attributes:
        robot_ids: (K,) int64 index of each node among the N robots (``possible_agents``).
        local_map: (K, C, d, d) float32 local maps (obstacles, teammates, goal in {0, 1};
            with ``trail_length > 0`` also the own trail, values in (0, 1]; with
            ``memory_scale > 0`` the obstacle memory in {0, 1}).
        lidar: (K, R) float32 ranges in metres.
        goal: (K, 2) float32 (dx, dy) to the goal in metres, clipped to length r_fov.
        neighbor_mask: (K, N) float32 1 for live teammates closer than r_com.
        neighbor_offset: (K, N, 2) float32 (dx, dy) to those teammates in metres.
        labels: (K,) int64 expert actions (0-7 directions, 8 stop).
        distance: (K,) float32 geodesic distance to goal in metres.
        costs: (K, 9) float32 geodesic cost of each action in metres (``inf`` for a
            colliding move; :func:`mrpp_env.planner.expert_decisions`).
        edge_index: (2, E) int64 node-local (0..K-1); row 0 source j, row 1 target i.
        edge_attr: (E, 2) float32 (r_ij metres, theta_ij radians in (-pi, pi]).
        world: global world id; step: env step of the state; index: index in the split.
    """

    robot_ids: torch.Tensor
    local_map: torch.Tensor
    lidar: torch.Tensor
    goal: torch.Tensor
    neighbor_mask: torch.Tensor
    neighbor_offset: torch.Tensor
    labels: torch.Tensor
    distance: torch.Tensor
    costs: torch.Tensor
    edge_index: torch.Tensor
    edge_attr: torch.Tensor
    world: int
    step: int
    index: int

    @property
    def num_nodes(self) -> int:
        return int(self.labels.shape[0])

    @property
    def num_edges(self) -> int:
        return int(self.edge_index.shape[1])

    @classmethod
    def from_snapshot(cls, snapshot: Snapshot, index: int = -1) -> TeamSample:
        """Tensors of one :class:`mrpp_env.datasets.Snapshot` (observations re-assembled)."""
        obs = snapshot.observations()
        graph = snapshot.graph()
        ids = obs.robot_ids
        return cls(
            robot_ids=torch.from_numpy(np.asarray(ids, dtype=np.int64)),
            local_map=torch.from_numpy(obs.local_map),
            lidar=torch.from_numpy(obs.lidar),
            goal=torch.from_numpy(obs.goal),
            neighbor_mask=torch.from_numpy(obs.neighbor_mask),
            neighbor_offset=torch.from_numpy(obs.neighbor_offset),
            labels=torch.from_numpy(snapshot.labels[ids].astype(np.int64)),
            distance=torch.from_numpy(snapshot.distance[ids].astype(np.float32)),
            costs=torch.from_numpy(np.ascontiguousarray(snapshot.costs[ids], dtype=np.float32)),
            edge_index=torch.from_numpy(np.ascontiguousarray(graph.edge_index, dtype=np.int64)),
            edge_attr=torch.from_numpy(np.ascontiguousarray(graph.edge_attr, dtype=np.float32)),
            world=int(snapshot.world),
            step=int(snapshot.step),
            index=int(index),
        )


@dataclass
class TeamBatch:
    """B team snapshots in the flat layout of the module docstring.

    Attributes:
        robot_ids, local_map, lidar, goal, neighbor_mask, neighbor_offset, labels,
            distance, costs: the :class:`TeamSample` node tensors concatenated,
            (sum K, ...).
        edge_index: (2, sum E) int64 batch-global node indices (source row 0, target
            row 1); edges never join two teams.
        edge_attr: (sum E, 2) float32 (r_ij metres, theta_ij radians).
        batch: (sum K,) int64 team index of each node.
        ptr: (B+1,) int64 node offsets; edge_ptr: (B+1,) int64 edge offsets.
        worlds, steps, indices: (B,) int64 world id, env step and split index per team.
        num_teams: B.
    """

    robot_ids: torch.Tensor
    local_map: torch.Tensor
    lidar: torch.Tensor
    goal: torch.Tensor
    neighbor_mask: torch.Tensor
    neighbor_offset: torch.Tensor
    labels: torch.Tensor
    distance: torch.Tensor
    costs: torch.Tensor
    edge_index: torch.Tensor
    edge_attr: torch.Tensor
    batch: torch.Tensor
    ptr: torch.Tensor
    edge_ptr: torch.Tensor
    worlds: torch.Tensor
    steps: torch.Tensor
    indices: torch.Tensor
    num_teams: int

    @property
    def num_nodes(self) -> int:
        return int(self.labels.shape[0])

    @property
    def num_edges(self) -> int:
        return int(self.edge_index.shape[1])

    def _map(self, fn) -> TeamBatch:
        return replace(
            self,
            **{
                f.name: fn(getattr(self, f.name))
                for f in fields(self)
                if isinstance(getattr(self, f.name), torch.Tensor)
            },
        )

    def to(self, device: str | torch.device, non_blocking: bool = False) -> TeamBatch:
        """A copy with every tensor on ``device``."""
        return self._map(lambda t: t.to(device, non_blocking=non_blocking))

    def pin_memory(self) -> TeamBatch:
        """A copy in page-locked memory (called by ``DataLoader(pin_memory=True)``;
        needs an accelerator: plain tensors raise without one)."""
        return self._map(lambda t: t.pin_memory())

    def is_pinned(self) -> bool:
        return all(
            getattr(self, f.name).is_pinned()
            for f in fields(self)
            if isinstance(getattr(self, f.name), torch.Tensor)
        )


def collate_teams(samples: Sequence[TeamSample]) -> TeamBatch:
    """Concatenate team samples into one flat :class:`TeamBatch` (module docstring).

    Team b's nodes become ``ptr[b]:ptr[b+1]`` and its node-local edges are shifted by
    ``ptr[b]``. Teams without edges (isolated robots) and, in principle, without nodes
    are fine.
    """
    if not samples:
        raise ValueError("collate_teams needs at least one sample")
    nodes = torch.tensor([s.num_nodes for s in samples], dtype=torch.int64)
    edges = torch.tensor([s.num_edges for s in samples], dtype=torch.int64)
    ptr = torch.zeros(len(samples) + 1, dtype=torch.int64)
    ptr[1:] = torch.cumsum(nodes, 0)
    edge_ptr = torch.zeros(len(samples) + 1, dtype=torch.int64)
    edge_ptr[1:] = torch.cumsum(edges, 0)
    node_tensors = {name: torch.cat([getattr(s, name) for s in samples]) for name in NODE_FIELDS}
    edge_index = torch.cat([s.edge_index for s in samples], dim=1)
    edge_index += torch.repeat_interleave(ptr[:-1], edges)[None, :]
    return TeamBatch(
        **node_tensors,
        edge_index=edge_index,
        edge_attr=torch.cat([s.edge_attr for s in samples]),
        batch=torch.repeat_interleave(torch.arange(len(samples)), nodes),
        ptr=ptr,
        edge_ptr=edge_ptr,
        worlds=torch.tensor([s.world for s in samples], dtype=torch.int64),
        steps=torch.tensor([s.step for s in samples], dtype=torch.int64),
        indices=torch.tensor([s.index for s in samples], dtype=torch.int64),
        num_teams=len(samples),
    )


def concat_batches(batches: Sequence[TeamBatch]) -> TeamBatch:
    """Several :class:`TeamBatch` es as one, equal to :func:`collate_teams` of all their
    samples in order (node offsets added to ``edge_index`` and ``ptr``, edge offsets to
    ``edge_ptr``, team offsets to ``batch``). Used to fold a batch into its neighbour
    (:func:`mrpp_agents.data.controls.shuffled_batches`)."""
    if not batches:
        raise ValueError("concat_batches needs at least one batch")

    def offsets(sizes: list[int]) -> list[int]:
        return [sum(sizes[:k]) for k in range(len(sizes) + 1)]

    nodes = offsets([b.num_nodes for b in batches])
    edges = offsets([b.num_edges for b in batches])
    teams = offsets([b.num_teams for b in batches])
    tail = torch.tensor([nodes[-1]]), torch.tensor([edges[-1]])
    return TeamBatch(
        **{name: torch.cat([getattr(b, name) for b in batches]) for name in NODE_FIELDS},
        edge_index=torch.cat([b.edge_index + o for b, o in zip(batches, nodes)], dim=1),
        edge_attr=torch.cat([b.edge_attr for b in batches]),
        batch=torch.cat([b.batch + o for b, o in zip(batches, teams)]),
        ptr=torch.cat([*(b.ptr[:-1] + o for b, o in zip(batches, nodes)), tail[0]]),
        edge_ptr=torch.cat([*(b.edge_ptr[:-1] + o for b, o in zip(batches, edges)), tail[1]]),
        worlds=torch.cat([b.worlds for b in batches]),
        steps=torch.cat([b.steps for b in batches]),
        indices=torch.cat([b.indices for b in batches]),
        num_teams=teams[-1],
    )
