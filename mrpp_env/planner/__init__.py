"""The expert's distance-to-goal oracle: geodesic distances on the static map.

The expert of the paper labels a robot at ``p`` with
``argmin_a [l_step + d(p + l_step·dir_a, G)]`` where ``d`` is the shortest-path length
to the goal ``G`` on the global map and a move that collides with an obstacle costs
infinity (DESIGN.md §4). Teammates are ignored: the expert is single-robot optimal on
the static map. This module provides ``d`` as a :class:`DistanceField` (one field per
goal and per map, never one search per query), the exact swept-disc move check
:func:`move_collides` and the labelling rule :func:`expert_actions`.

Configuration space
    A robot is a disc of radius ``r``; its centre must stay outside every obstacle
    inflated by ``inflation = r + margin`` and inside the box ``[inflation,
    W - inflation]²``. Each inflated rectangle is approximated from outside by its
    circumscribing convex octagon (:func:`mrpp_env.geometry.inflated_polygons`, which
    exceeds the exact rounded rectangle by at most ~8 % of the inflation at the corners).
    Octagons may overlap. "Blocked" means strictly inside an octagon (deeper than
    ``1e-9`` m); the boundary is free, so paths may touch and run along octagon edges.

:class:`VisibilityGraphPlanner` (default): exact geodesic distance
    Shortest paths among convex polygons bend only at polygon vertices, so the graph
    over the octagon vertices that lie inside the box and not strictly inside another
    octagon is enough (intersection points of overlapping octagons are concave corners
    of free space and never bend a shortest path). An edge ``(u, v)`` exists iff the
    segment is tangent to the octagons of both endpoints (a non-tangent edge can never
    lie on a shortest path; this prunes most pairs cheaply) and does not cross the
    interior of any octagon (Cyrus-Beck clipping against every octagon shrunk by
    ``1e-7`` m, after bounding-box culling). The box is convex, so segments between
    in-box points stay in it. Segment and point tests look only at the octagons of the
    cells of a uniform grid (:mod:`mrpp_env._spatial`) that the segment passes through
    (a superset of those it can cross, so the answer is that of testing all), the
    octagon that blocked the previous, nearby segment first.

    Per goal, Dijkstra (binary heap over the edges in compressed rows, O(E log V))
    runs from the goal over the graph, the goal being joined to the vertices it sees
    at which the segment is tangent to their octagon (the last bend of a shortest path
    is such a vertex; the others are never candidates of a query's minimum):
    ``D_g(v)`` for every vertex, exact at every vertex a shortest path can bend at. For 15 goals this is cheaper than the all-pairs vertex
    distances the design brief mentions (15 single-source runs instead of V of them)
    and gives the same answers; its distances equal those of a dense O(V²) Dijkstra on
    the same edges bit for bit (both solve ``d[v] = min(seed_v, min_u fl(d[u] + w))``).

    Query ``d(q, g)``: ``|q - g|`` if ``g`` is visible from ``q``, else
    ``min_v |q - v| + D_g(v)`` over vertices ``v`` visible from ``q``. Visibility is
    tested in increasing order of the bound ``|q - v| + D_g(v)``, stopping at the first
    visible vertex (its bound is then exactly the minimum). Only vertices at which the
    segment from ``q`` is tangent to their octagon are candidates (the first bend of a
    shortest path is such a vertex); the vertices are grouped by grid cell and a cell's
    join the candidates only when its lower bound ``dist(q, cell) + min D_g`` comes up,
    so vertices far from every near-shortest path are never looked at; and when
    consecutive queries share a goal (the 9 candidate moves of one robot) the previous
    answer plus the hop between them bounds the next one. None of these shortcuts
    changes a result. All queries of one call run in a single numba kernel (~1.3 µs per
    query at 30 obstacles, ~20 µs at 480 obstacles in an 80 m arena).

    Points in the inflation zone: robots may physically be closer to an obstacle than
    ``r + margin`` (a candidate move may also end there). Such a point, or one outside
    the box, is first projected onto the nearest free point (the nearest point of the
    boundary of the free space: a projection onto an octagon or box edge, or an
    intersection point of two such edges, precomputed at build time) and the projection
    distance is added to the geodesic from there. The result is finite, at least the
    straight-line distance, and grows as a point moves deeper into the zone, so the
    greedy expert steers out of it. A goal in the inflation zone is projected the same
    way at build time. If the projected point lies in a pocket disconnected from the
    goal the distance is ``inf``.

:class:`GridPlanner` (the paper's option)
    An 8-connected grid of nodes at the centres of ``resolution``-sized cells
    (0.05 m → 400 × 400 in a 20 m arena). A node is blocked if it is strictly inside an
    octagon or outside ``[inflation, W - inflation]²``; diagonal moves need both
    orthogonal neighbours free (no corner cutting). Dijkstra (numba, binary heap) per
    goal, seeded at the free nodes of the goal's cell with their Euclidean offsets,
    gives a field of shape ``(G, n, n)``. Query: bilinear interpolation of the field
    when the 4 surrounding nodes are finite, else ``min(field(node) + |q - node|)`` over
    the free nodes of the first ring of nodes around ``q`` that has a free one, plus two
    more rings (the nearest free nodes; ``inf`` if they cannot reach the goal). The grid overestimates geodesic length by up to ~8 % with a
    direction bias; it exists to reproduce the paper.

:func:`fine_grid_reference_distance`
    A slow, independent reference for tests: Dijkstra on a grid whose moves are all
    ``(dx, dy)`` with ``max(|dx|, |dy|) ≤ neighbourhood`` and ``gcd = 1``, each move's
    segment checked exactly against the same octagons. Its paths are valid paths, so it
    never underestimates; direction quantisation overestimates by < 0.5 % (for 5).

:func:`move_collides` uses the true obstacle rectangles (not the octagons) and the
robot radius: a move collides if the swept disc comes closer than ``r`` to a rectangle
or leaves ``[r, W - r]²``. A robot that already penetrates (pymunk allows ~1 cm) may
still make moves that do not increase the penetration; in free space the rule is
exactly the swept-disc test.
"""

from mrpp_env.planner.expert import expert_actions, expert_decisions, move_collides
from mrpp_env.planner.field import DistanceField, build_distance_field
from mrpp_env.planner.grid import GridPlanner, fine_grid_reference_distance
from mrpp_env.planner.visibility import VisibilityGraphPlanner

__all__ = [
    "DistanceField",
    "GridPlanner",
    "VisibilityGraphPlanner",
    "build_distance_field",
    "expert_actions",
    "expert_decisions",
    "fine_grid_reference_distance",
    "move_collides",
]
