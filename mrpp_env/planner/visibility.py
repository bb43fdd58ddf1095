"""The exact planner: visibility graph over inflated octagons (see :mod:`mrpp_env.planner`)."""

from __future__ import annotations

import numpy as np

from mrpp_env._spatial import BoxGrid, box_grid
from mrpp_env.planner import _free_space
from mrpp_env.planner._free_space import (
    EPS_FREE,
    EPS_SEGMENT,
    _boundary_crossings,
    _check_inputs,
    _check_query,
    _octagon_data,
    _points_blocked_array,
    _project_points,
)
from mrpp_env.planner._graph_query import _query_layout, _visibility_query
from mrpp_env.planner._tangent_graph import _csr, _edge_lists, _goal_vertex_distances


class VisibilityGraphPlanner:
    """Exact geodesic distance over octagon-inflated obstacles (the default expert).

    See the module docstring for the algorithm. Build with :meth:`build`.

    Attributes:
        goals: (G, 2) float64 goal positions (as given), metres.
        arena_size: W in metres.
        inflation: obstacle inflation in metres (robot radius + margin).
        polygons: (M, 8, 2) inflated octagons, counter-clockwise.
        vertices: (V, 2) graph vertices (free octagon vertices inside the box).
        edges: ``(start, target, weight)``, the tangent visibility graph in compressed
            rows: the edges of vertex ``u`` go to ``target[start[u]:start[u + 1]]``
            (int64) with lengths ``weight[...]`` (float64, metres); both directions.
        grid: the octagons' :class:`~mrpp_env._spatial.BoxGrid` (visibility culling).
        query_layout: the distance query's
            :class:`~mrpp_env.planner._graph_query.QueryLayout` (sorted scan below
            :data:`~mrpp_env.planner._graph_query.QUERY_CELLS_MIN_VERTICES` vertices,
            else cells).
        vertex_distance: (G, V) distance from each goal to each vertex along the graph
            (geodesic at the vertices tangent from the goal or reached through them; see
            :func:`~mrpp_env.planner._tangent_graph._goal_vertex_distances`).
        projected_goals: (G, 2) goals moved onto free space (equal to ``goals`` unless a
            goal lies in an inflation zone), with ``goal_offset`` (G,) the move length.
    """

    def __init__(
        self,
        *,
        goals: np.ndarray,
        arena_size: float,
        inflation: float,
        polygons: np.ndarray,
        normals: np.ndarray,
        offsets: np.ndarray,
        bbox: np.ndarray,
        crossings: np.ndarray,
        vertices: np.ndarray,
        prev_next: np.ndarray,
        edges: tuple[np.ndarray, np.ndarray, np.ndarray],
        grid: BoxGrid,
        vertex_distance: np.ndarray,
        projected_goals: np.ndarray,
        goal_offset: np.ndarray,
    ) -> None:
        self.goals = goals
        self.arena_size = float(arena_size)
        self.inflation = float(inflation)
        self.polygons = polygons
        self._normals = normals
        self._offsets = offsets
        self._bbox = bbox
        self._crossings = crossings
        self.vertices = vertices
        self.query_layout = _query_layout(vertices, prev_next, vertex_distance)
        self.edges = edges
        self.grid = grid
        self.vertex_distance = vertex_distance
        self.projected_goals = projected_goals
        self.goal_offset = goal_offset
        self._lo = self.inflation
        self._hi = self.arena_size - self.inflation

    @property
    def edge_length(self) -> np.ndarray:
        """(V, V) float64 edge lengths (``inf``: no edge, 0 on the diagonal), made from
        :attr:`edges` on each access (O(V²) memory; for inspection and tests)."""
        start, target, weight = self.edges
        n = len(self.vertices)
        dense = np.full((n, n), np.inf)
        rows = np.repeat(np.arange(n), np.diff(start))
        dense[rows, target] = weight
        dense[np.arange(n), np.arange(n)] = 0.0
        return dense

    @classmethod
    def build(
        cls, obstacles: np.ndarray, goals: np.ndarray, arena_size: float, inflation: float
    ) -> VisibilityGraphPlanner:
        """Build the visibility graph and the per-goal vertex distances of one map.

        Args:
            obstacles: (M, 5) rows ``[cx, cy, length, width, angle]`` (metres, radians).
            goals: (G, 2) goal positions in metres.
            arena_size: W in metres; the arena is ``[0, W]²``.
            inflation: obstacle and wall inflation in metres (robot radius + margin).

        Returns:
            The planner (about 3 ms for 40 obstacles and 15 goals, once compiled).
        """
        obstacles, goals = _check_inputs(obstacles, goals, arena_size, inflation)
        arena_size = float(arena_size)
        inflation = float(inflation)
        lo, hi = inflation, arena_size - inflation
        polys, normals, offsets, bbox = _octagon_data(obstacles, inflation)
        # (below GRID_MIN_OCTAGONS, one cell holds every octagon)
        cell = None if len(polys) >= _free_space.GRID_MIN_OCTAGONS else 1e9
        grid = box_grid(bbox[:, :4], cell=cell)
        crossings = _boundary_crossings(polys, bbox, lo, hi, normals, offsets, EPS_FREE)
        flat = polys.reshape(-1, 2)
        prev_all = np.roll(polys, 1, axis=1).reshape(-1, 2)
        next_all = np.roll(polys, -1, axis=1).reshape(-1, 2)
        keep = ~_points_blocked_array(flat, lo, hi, normals, offsets, bbox, EPS_FREE, grid)
        verts = np.ascontiguousarray(flat[keep])
        prev_v = np.ascontiguousarray(prev_all[keep])
        next_v = np.ascontiguousarray(next_all[keep])
        n = len(verts)
        edges = _csr(n, *_edge_lists(verts, prev_v, next_v, normals, offsets, bbox, grid))
        proj_goals, goal_offset = _project_points(
            goals, lo, hi, polys, normals, offsets, bbox, crossings, EPS_FREE, grid
        )
        vertex_distance = np.full((len(goals), n), np.inf)
        _goal_vertex_distances(
            proj_goals,
            goal_offset,
            verts,
            prev_v,
            next_v,
            *edges,
            normals,
            offsets,
            bbox,
            EPS_SEGMENT,
            *grid,
            vertex_distance,
            np.empty(n),
            np.empty(n, dtype=np.int64),
            np.empty(n, dtype=np.int64),
        )
        return cls(
            goals=goals,
            arena_size=arena_size,
            inflation=inflation,
            polygons=polys,
            normals=normals,
            offsets=offsets,
            bbox=bbox,
            crossings=crossings,
            vertices=verts,
            prev_next=np.concatenate([prev_v, next_v], axis=1),
            edges=edges,
            grid=grid,
            vertex_distance=vertex_distance,
            projected_goals=proj_goals,
            goal_offset=goal_offset,
        )

    def distance(self, points: np.ndarray, goal_ids: np.ndarray) -> np.ndarray:
        """Geodesic distance from points to their goals.

        Args:
            points: (K, 2) positions in metres (anywhere; blocked points are projected).
            goal_ids: (K,) int indices into ``goals``.

        Returns:
            (K,) float64 metres; ``inf`` where the goal is unreachable.
        """
        points, goal_ids = _check_query(points, goal_ids, len(self.goals))
        out = np.empty(len(points))
        layout = self.query_layout
        n_vertices = len(self.vertices)
        n_cells = layout.cell_min.shape[1]
        _visibility_query(
            points,
            goal_ids,
            self._lo,
            self._hi,
            *layout,
            self.projected_goals,
            self.goal_offset,
            self.polygons,
            self._normals,
            self._offsets,
            self._bbox,
            self._crossings,
            EPS_FREE,
            EPS_SEGMENT,
            *self.grid,
            out,
            np.empty(n_vertices),
            np.empty(n_vertices, dtype=np.int64),
            np.empty(n_cells),
            np.empty(n_cells, dtype=np.int64),
        )
        return out
