"""Shared by the planner and expert tests (test_planner.py, test_expert.py): the default
arena and inflation, hypothesis settings, random worlds as the env draws them, free
points, and a point-segment distance."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from mrpp_env.config import EnvConfig
from mrpp_env.geometry import point_rectangle_distance

W = 20.0
RADIUS = 0.2
CONFIG = EnvConfig()
INFLATION = CONFIG.robot_radius + CONFIG.planner_margin  # the env's default
SETTINGS = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)


def random_obstacles(rng: np.random.Generator, count: int, map_type: str) -> np.ndarray:
    """(count, 5) rectangles 1/2/3 m × 0.5 m, as the env draws them."""
    if map_type == "simple":
        angle = rng.choice([0.0, math.pi / 2, math.pi], size=count, p=[0.25, 0.5, 0.25])
    else:
        angle = rng.uniform(0.0, 2 * math.pi, size=count)
    return np.column_stack(
        [
            rng.uniform(0.0, W, size=(count, 2)),
            rng.choice([1.0, 2.0, 3.0], size=count),
            np.full(count, 0.5),
            angle,
        ]
    )


def clear_of(points: np.ndarray, obstacles: np.ndarray, clearance: float) -> np.ndarray:
    """(K,) bool: at least ``clearance`` from every rectangle and wall."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    ok = np.all((points >= clearance) & (points <= W - clearance), axis=1)
    if len(obstacles):
        ok &= point_rectangle_distance(points, obstacles).min(axis=1) >= clearance
    return ok


def free_points(
    rng: np.random.Generator,
    obstacles: np.ndarray,
    count: int,
    clearance: float = RADIUS + 0.05,
    step: float | None = None,
) -> np.ndarray:
    """``count`` points with ``clearance`` (on a ``step`` lattice if given)."""
    out: list[np.ndarray] = []
    while sum(len(o) for o in out) < count:
        p = rng.uniform(0.0, W, size=(256, 2))
        if step is not None:
            p = np.round(p / step) * step
        out.append(p[clear_of(p, obstacles, clearance)])
    return np.concatenate(out)[:count]


def point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (..., 2) to segments a-b (..., 2)."""
    ab = b - a
    denom = np.maximum((ab * ab).sum(-1), 1e-300)
    t = np.clip(((p - a) * ab).sum(-1) / denom, 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - p, axis=-1)


def world_strategy() -> st.SearchStrategy:
    return st.tuples(
        st.integers(0, 2**32 - 1), st.sampled_from(["simple", "complex"]), st.integers(20, 40)
    )
