"""Rendering of the MRPP world: RGB frames with Pillow, animated GIFs, a human viewer.

Rendering is a pure function of a :class:`RenderScene` (a snapshot the env fills from
its state); it never feeds back into observations. Only numpy and Pillow are needed;
matplotlib is imported lazily, and only by :class:`HumanViewer` (``render_mode="human"``,
``pip install mrpp-geognn[human]``).

Modules
    This module owns the scene, the colours and :func:`render_frame`; what is done with
    the frames, :func:`save_gif` and :class:`HumanViewer`, lives in
    :mod:`mrpp_env.frames` and is re-exported here.

Coordinates
    The arena ``[0, W]²`` fills the whole square image. World ``+x`` points right and
    world ``+y`` points **up**: the world point ``(x, y)`` lands at pixel column
    ``x·S/W`` and row ``(W − y)·S/W`` for an ``S``-pixel image (rows are flipped so
    that a robot at ``(2, 18)`` in a 20 m arena appears near the top-left corner).

Antialiasing
    Shapes are drawn at ``supersample`` times the output size (default 2) and reduced
    with a box filter (:meth:`PIL.Image.Image.reduce`); the text is drawn afterwards at
    the output resolution so it stays crisp. A 512-pixel frame with 15 robots, 40
    obstacles, trajectories, edges and a 360-ray lidar fan takes about 5 ms on one core.

Layers, bottom to top, and colours (RGB)
    =====================  =========================================================
    background             white ``(255, 255, 255)``
    lidar fan              polygon through the hit points of ``lidar_robot``'s rays,
                           filled with red ``LIDAR_COLOR`` = ``(214, 39, 40)`` at alpha
                           ``LIDAR_ALPHA`` = 70/255 (``LIDAR_FILL`` = ``(244, 196, 196)``;
                           as the bottom layer on white the blend is exact and free),
                           with an opaque thin red outline
    obstacles              filled grey ``OBSTACLE_FILL`` = ``(150, 150, 150)`` with a
                           dark border ``OBSTACLE_EDGE`` = ``(60, 60, 60)``
    arena walls            dark frame ``(60, 60, 60)`` along the image border
    trajectories           thin polyline (about 1 output pixel) in the robot's colour
                           faded halfway to white
    communication edges    thin light-blue ``EDGE_COLOR`` = ``(120, 170, 230)`` lines,
                           only between two live (``active``) robots
    goals                  an "×" of the robot's colour, arms of half-length
                           ``1.2·robot_radius``
    robots                 discs of radius ``robot_radius``: live robots filled with
                           their colour and a dark outline; parked robots that
                           ``reached`` their goal hollow (a white disc with a thick
                           ring of their colour); other inactive robots faded (their
                           colour 60 % towards white) with a grey outline
    text                   ``"step {step}"`` followed by ``title`` in the top-left
                           corner, dark text on an opaque white box (Pillow's default
                           font)
    =====================  =========================================================

    Robot ``i`` has colour ``PALETTE[i % 20]``: matplotlib's *tab20* colours, hard-coded
    and reordered so that the ten saturated colours come first (robots 0–9), then
    their light variants (robots 10–19).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mrpp_env.geometry import rectangle_corners

__all__ = [
    "EDGE_COLOR",
    "LIDAR_COLOR",
    "LIDAR_FILL",
    "OBSTACLE_EDGE",
    "OBSTACLE_FILL",
    "PALETTE",
    "RenderScene",
    "render_frame",
    "robot_color",
]

RGB = tuple[int, int, int]

PALETTE: tuple[RGB, ...] = (
    # tab10 (saturated halves of tab20)
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    # the light halves of tab20
    (174, 199, 232),
    (255, 187, 120),
    (152, 223, 138),
    (255, 152, 150),
    (197, 176, 213),
    (196, 156, 148),
    (247, 182, 210),
    (199, 199, 199),
    (219, 219, 141),
    (158, 218, 229),
)
"""20 robot colours (RGB): tab20, saturated colours first; robot ``i`` uses ``i % 20``."""

BACKGROUND: RGB = (255, 255, 255)
OBSTACLE_FILL: RGB = (150, 150, 150)
OBSTACLE_EDGE: RGB = (60, 60, 60)
WALL_COLOR: RGB = (60, 60, 60)
EDGE_COLOR: RGB = (120, 170, 230)
LIDAR_COLOR: RGB = (214, 39, 40)
LIDAR_ALPHA: int = 70
LIDAR_FILL: RGB = tuple(  # type: ignore[assignment]
    round(b + (c - b) * LIDAR_ALPHA / 255) for c, b in zip(LIDAR_COLOR, BACKGROUND, strict=True)
)
"""LIDAR_COLOR at alpha LIDAR_ALPHA over the white background: (244, 196, 196)."""
ROBOT_EDGE: RGB = (40, 40, 40)
FADED_EDGE: RGB = (150, 150, 150)
TEXT_COLOR: RGB = (20, 20, 20)


def robot_color(i: int) -> RGB:
    """RGB colour of robot ``i`` (``PALETTE[i % 20]``)."""
    return PALETTE[int(i) % len(PALETTE)]


def _fade(color: RGB, amount: float) -> RGB:
    """Blend ``color`` towards white by ``amount`` in [0, 1]."""
    return tuple(int(round(c + (255 - c) * amount)) for c in color)  # type: ignore[return-value]


def _fail(name: str, requirement: str, value: Any) -> None:
    shown = f"array of shape {value.shape}" if isinstance(value, np.ndarray) else repr(value)
    raise ValueError(f"RenderScene.{name} must be {requirement}, got {shown}")


def _array(name: str, value: Any, dtype: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Coerce ``value`` to ``dtype`` and check its shape (``None`` = any length)."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError):
        _fail(name, f"convertible to a {np.dtype(dtype).name} array", value)
    ok = arr.ndim == len(shape) and all(
        s is None or s == a for s, a in zip(shape, arr.shape, strict=True)
    )
    if not ok:
        want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ")"
        _fail(name, f"of shape {want}", arr)
    if arr.dtype.kind == "f" and not np.all(np.isfinite(arr)):
        _fail(name, "finite", value)
    return arr


@dataclass(frozen=True)
class RenderScene:
    """Everything needed to draw one frame (a snapshot of the env state).

    Array fields are coerced to numpy arrays and validated on construction; a bad
    field raises :class:`ValueError` naming it.

    Attributes:
        arena_size: W in metres; the arena is ``[0, W]²``.
        obstacles: (M, 5) float, rows ``[cx, cy, length, width, angle]`` (metres,
            radians), see :mod:`mrpp_env.geometry`. M may be 0.
        robot_radius: disc radius in metres.
        positions: (N, 2) float robot centres, metres.
        goals: (N, 2) float goal positions, metres.
        active: (N,) bool, robots still moving; the others are parked.
        reached: (N,) bool, robots that reached their goal (drawn hollow).
        edges: (2, E) int communication edges, indices into the N robots (either or
            both directions); only edges between two active robots are drawn.
        lidar_robot: index of the robot whose lidar fan is drawn, or ``None``.
        lidar_ranges: (R,) float ranges in metres of ``lidar_robot``'s rays, ray ``k``
            at angle ``2πk/R`` counter-clockwise from +x; required (R >= 3) when
            ``lidar_robot`` is set, ignored otherwise.
        trajectories: N arrays (T_i, 2) of past positions in metres (an empty
            sequence draws none; arrays with fewer than 2 points draw nothing).
        step: env step counter shown in the corner.
        title: optional text shown after the step counter.
    """

    arena_size: float
    obstacles: np.ndarray
    robot_radius: float
    positions: np.ndarray
    goals: np.ndarray
    active: np.ndarray
    reached: np.ndarray
    edges: np.ndarray
    lidar_robot: int | None = None
    lidar_ranges: np.ndarray | None = None
    trajectories: Sequence[np.ndarray] = field(default_factory=tuple)
    step: int = 0
    title: str | None = None

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        for name in ("arena_size", "robot_radius"):
            value = getattr(self, name)
            number = isinstance(value, (int, float, np.floating, np.integer))
            if isinstance(value, bool) or not number or not np.isfinite(value) or value <= 0:
                _fail(name, "a finite number > 0", value)
            put(name, float(value))
        positions = _array("positions", self.positions, np.float64, (None, 2))
        n = len(positions)
        put("positions", positions)
        put("goals", _array("goals", self.goals, np.float64, (n, 2)))
        put("obstacles", _array("obstacles", self.obstacles, np.float64, (None, 5)))
        put("active", _array("active", self.active, bool, (n,)))
        put("reached", _array("reached", self.reached, bool, (n,)))
        edges = np.asarray(self.edges)
        if edges.size == 0:
            edges = np.zeros((2, 0), dtype=np.int64)
        if edges.dtype.kind not in "iu":
            _fail("edges", "an integer array", edges)
        edges = _array("edges", edges, np.int64, (2, None))
        if edges.size and (edges.min() < 0 or edges.max() >= n):
            _fail("edges", f"indices in [0, {n})", edges.tolist())
        put("edges", edges)
        if self.lidar_robot is None:
            put("lidar_ranges", None)
        else:
            lr = self.lidar_robot
            if isinstance(lr, bool) or not isinstance(lr, (int, np.integer)) or not 0 <= lr < n:
                _fail("lidar_robot", f"None or an integer in [0, {n})", lr)
            put("lidar_robot", int(lr))
            if self.lidar_ranges is None:
                _fail("lidar_ranges", "an (R,) array when lidar_robot is set", None)
            ranges = _array("lidar_ranges", self.lidar_ranges, np.float64, (None,))
            if len(ranges) < 3 or ranges.min() < 0:
                _fail("lidar_ranges", "at least 3 non-negative ranges", ranges)
            put("lidar_ranges", ranges)
        if len(self.trajectories) not in (0, n):
            _fail("trajectories", f"a sequence of 0 or {n} arrays", len(self.trajectories))
        put(
            "trajectories",
            tuple(
                _array(f"trajectories[{i}]", t, np.float64, (None, 2))
                for i, t in enumerate(self.trajectories)
            ),
        )
        if isinstance(self.step, bool) or not isinstance(self.step, (int, np.integer)):
            _fail("step", "an integer", self.step)
        put("step", int(self.step))
        if self.title is not None and not isinstance(self.title, str):
            _fail("title", "None or a str", self.title)


@functools.lru_cache(maxsize=8)
def _font(size: int) -> ImageFont.ImageFont | ImageFont.FreeTypeFont:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow without FreeType: fixed-size bitmap font
        return ImageFont.load_default()


def _flat(points: np.ndarray) -> list[float]:
    """(K, 2) pixel points -> flat ``[x0, y0, x1, y1, ...]`` list for ImageDraw."""
    return points.reshape(-1).tolist()


def render_frame(scene: RenderScene, size_px: int = 512, *, supersample: int = 2) -> np.ndarray:
    """Draw ``scene`` as an RGB image (layers and colours: see the module docstring).

    Args:
        scene: the snapshot to draw.
        size_px: side of the square output image in pixels (>= 16).
        supersample: drawing-resolution factor for antialiasing (1 = none, default 2).

    Returns:
        (size_px, size_px, 3) uint8 RGB array; row 0 is the top (world ``y = W``).
    """
    if isinstance(size_px, bool) or not isinstance(size_px, (int, np.integer)) or size_px < 16:
        raise ValueError(f"size_px must be an integer >= 16, got {size_px!r}")
    if (
        isinstance(supersample, bool)
        or not isinstance(supersample, (int, np.integer))
        or not 1 <= supersample <= 8
    ):
        raise ValueError(f"supersample must be an integer in [1, 8], got {supersample!r}")
    ss = int(supersample)
    side = int(size_px) * ss
    w = scene.arena_size
    scale = side / w  # pixels per metre at drawing resolution

    def to_px(xy: np.ndarray) -> np.ndarray:
        out = np.empty(xy.shape, dtype=np.float64)
        out[..., 0] = xy[..., 0] * scale
        out[..., 1] = (w - xy[..., 1]) * scale
        return out

    img = Image.new("RGB", (side, side), BACKGROUND)
    draw = ImageDraw.Draw(img)
    thin = max(1, ss)  # about one output pixel

    # Lidar fan. It is the first layer on a uniform white background, so a translucent
    # fill equals an opaque fill with the blended colour (no alpha compositing needed).
    n = len(scene.positions)
    if scene.lidar_robot is not None and scene.lidar_ranges is not None:
        ranges = scene.lidar_ranges
        theta = 2.0 * np.pi * np.arange(len(ranges)) / len(ranges)
        hits = scene.positions[scene.lidar_robot] + ranges[:, None] * np.stack(
            [np.cos(theta), np.sin(theta)], axis=1
        )
        poly = _flat(to_px(hits))
        draw.polygon(poly, fill=LIDAR_FILL)
        draw.line(poly + poly[:2], fill=LIDAR_COLOR, width=thin)

    # Obstacles and walls.
    # (A wide polygon outline is slow in Pillow: fill the rectangle with the border
    # colour, then the rectangle shrunk by the border width with the fill colour.)
    if len(scene.obstacles):
        obstacles = scene.obstacles
        border = max(1, ss) / scale  # metres
        inner = obstacles.copy()
        inner[:, 2:4] -= 2.0 * border
        has_inner = (inner[:, 2] > 0) & (inner[:, 3] > 0)
        outer_px = to_px(rectangle_corners(obstacles))
        inner_px = to_px(rectangle_corners(inner))
        for k in range(len(obstacles)):
            draw.polygon(_flat(outer_px[k]), fill=OBSTACLE_EDGE)
            if has_inner[k]:
                draw.polygon(_flat(inner_px[k]), fill=OBSTACLE_FILL)
    wall = max(2, 2 * ss)
    draw.rectangle((0, 0, side - 1, side - 1), outline=WALL_COLOR, width=wall)

    colors = [robot_color(i) for i in range(n)]
    pos = to_px(scene.positions)
    goals = to_px(scene.goals)

    # Trajectories.
    for i, traj in enumerate(scene.trajectories):
        if len(traj) >= 2:
            draw.line(_flat(to_px(traj)), fill=_fade(colors[i], 0.5), width=thin)

    # Communication edges between live robots.
    if scene.edges.shape[1]:
        src, dst = scene.edges
        keep = scene.active[src] & scene.active[dst] & (src != dst)
        lo, hi = np.minimum(src[keep], dst[keep]), np.maximum(src[keep], dst[keep])
        pairs = np.unique(lo * n + hi)  # each undirected edge once
        for a, b in zip((pairs // n).tolist(), (pairs % n).tolist(), strict=True):
            draw.line((*pos[a], *pos[b]), fill=EDGE_COLOR, width=thin)

    # Goals: an "x" per robot.
    r_px = max(scene.robot_radius * scale, 2.0 * ss)
    arm = 1.2 * r_px / np.sqrt(2.0)
    goal_width = max(2, round(0.35 * r_px))
    for i in range(n):
        gx, gy = goals[i]
        draw.line((gx - arm, gy - arm, gx + arm, gy + arm), fill=colors[i], width=goal_width)
        draw.line((gx - arm, gy + arm, gx + arm, gy - arm), fill=colors[i], width=goal_width)

    # Robots: inactive first so live robots are drawn on top.
    ring = max(2, round(0.35 * r_px))
    outline = max(1, round(0.15 * r_px))
    order = sorted(range(n), key=lambda i: bool(scene.active[i]))
    for i in order:
        x, y = pos[i]
        box = (x - r_px, y - r_px, x + r_px, y + r_px)
        if scene.active[i]:
            draw.ellipse(box, fill=colors[i], outline=ROBOT_EDGE, width=outline)
        elif scene.reached[i]:
            draw.ellipse(box, fill=BACKGROUND, outline=colors[i], width=ring)
        else:
            draw.ellipse(box, fill=_fade(colors[i], 0.6), outline=FADED_EDGE, width=outline)

    if ss > 1:
        img = img.reduce(ss)

    # Text at output resolution.
    text = f"step {scene.step}" + (f"  {scene.title}" if scene.title else "")
    font = _font(max(10, int(size_px) // 40))
    tdraw = ImageDraw.Draw(img)
    margin = max(2, int(size_px) // 128)
    left, top, right, bottom = tdraw.textbbox((2 * margin, 2 * margin), text, font=font)
    tdraw.rectangle(
        (left - margin, top - margin, right + margin, bottom + margin),
        fill=BACKGROUND,
        outline=WALL_COLOR,
    )
    tdraw.text((2 * margin, 2 * margin), text, fill=TEXT_COLOR, font=font)
    return np.asarray(img, dtype=np.uint8)
