"""Tests of mrpp_env.render: frame layout (y up), layers, GIF round-trip, human viewer."""

from __future__ import annotations

import sys
import types

import numpy as np
import pytest
from PIL import Image

from mrpp_env.frames import HumanViewer, save_gif
from mrpp_env.render import EDGE_COLOR, OBSTACLE_FILL, RenderScene, render_frame, robot_color

W = 20.0
SIZE = 256
PX_PER_M = SIZE / W


def to_pixel(x: float, y: float) -> tuple[int, int]:
    """World (x, y) -> (row, col) of the output image (y up)."""
    return int((W - y) * PX_PER_M), int(x * PX_PER_M)


def make_scene(**overrides) -> RenderScene:
    """Two robots, one obstacle: robot 0 top-left at (2, 18), robot 1 at (12, 6)."""
    fields = dict(
        arena_size=W,
        obstacles=np.array([[14.0, 14.0, 3.0, 1.0, 0.0]]),
        robot_radius=0.4,
        positions=np.array([[2.0, 18.0], [12.0, 6.0]]),
        goals=np.array([[17.0, 3.0], [4.0, 4.0]]),
        active=np.array([True, True]),
        reached=np.array([False, False]),
        edges=np.zeros((2, 0), dtype=np.int64),
        lidar_robot=None,
        lidar_ranges=None,
        trajectories=[np.array([[1.0, 17.0], [2.0, 18.0]]), np.zeros((0, 2))],
        step=3,
        title=None,
    )
    fields.update(overrides)
    return RenderScene(**fields)


def test_shape_dtype_and_default_size():
    frame = render_frame(make_scene(), SIZE)
    assert frame.shape == (SIZE, SIZE, 3)
    assert frame.dtype == np.uint8
    assert render_frame(make_scene()).shape == (512, 512, 3)


def test_robot_and_obstacle_in_place_with_y_up():
    frame = render_frame(make_scene(), SIZE)
    r, c = to_pixel(2.0, 18.0)
    assert r < SIZE // 4 and c < SIZE // 4  # top-left quadrant
    assert tuple(frame[r, c]) == robot_color(0)
    # The mirrored location (y down) is empty background.
    assert tuple(frame[SIZE - 1 - r, c]) == (255, 255, 255)
    r1, c1 = to_pixel(12.0, 6.0)
    assert tuple(frame[r1, c1]) == robot_color(1)
    ro, co = to_pixel(14.0, 14.0)
    assert tuple(frame[ro, co]) == OBSTACLE_FILL
    assert frame[ro, co, 0] == frame[ro, co, 1] == frame[ro, co, 2]


def test_rotated_obstacle_covers_its_long_axis():
    # A 4 m x 0.5 m bar rotated by 90 deg spans y in [8, 12] at x = 10.
    scene = make_scene(obstacles=np.array([[10.0, 10.0, 4.0, 0.5, np.pi / 2]]))
    frame = render_frame(scene, SIZE)
    assert tuple(frame[to_pixel(10.0, 11.5)]) == OBSTACLE_FILL
    assert tuple(frame[to_pixel(11.5, 10.0)]) == (255, 255, 255)


def test_lidar_fan_changes_pixels():
    base = render_frame(make_scene(), SIZE)
    ranges = np.full(360, 3.0)
    with_lidar = render_frame(make_scene(lidar_robot=1, lidar_ranges=ranges), SIZE)
    diff = np.any(base != with_lidar, axis=-1)
    assert diff.sum() > 500
    # Inside the fan (2 m right of robot 1) the background turns reddish.
    px = with_lidar[to_pixel(14.0, 6.0)]
    assert px[0] > px[1] and px[0] > px[2]
    # Far away from the fan nothing changed.
    assert not diff[to_pixel(2.0, 2.0)]


def test_edges_change_pixels_only_between_live_robots():
    edges = np.array([[0, 1], [1, 0]])
    base = render_frame(make_scene(), SIZE)
    linked = render_frame(make_scene(edges=edges), SIZE)
    diff = np.any(base != linked, axis=-1)
    assert diff.sum() > 50
    midpoint = linked[to_pixel(7.0, 12.0)]
    assert np.abs(midpoint.astype(int) - EDGE_COLOR).max() < 60
    parked = dict(active=np.array([True, False]), reached=np.array([False, True]))
    no_live_edge = render_frame(make_scene(edges=edges, **parked), SIZE)
    assert np.array_equal(no_live_edge, render_frame(make_scene(**parked), SIZE))


def test_reached_robot_drawn_hollow():
    scene = make_scene(active=np.array([False, True]), reached=np.array([True, False]))
    frame = render_frame(scene, SIZE)
    assert tuple(frame[to_pixel(2.0, 18.0)]) == (255, 255, 255)  # hollow centre
    assert tuple(frame[to_pixel(12.0, 6.0)]) == robot_color(1)


def test_title_and_supersample_options():
    plain = render_frame(make_scene(), SIZE)
    titled = render_frame(make_scene(title="hello"), SIZE)
    assert not np.array_equal(plain, titled)
    assert render_frame(make_scene(), SIZE, supersample=1).shape == (SIZE, SIZE, 3)
    with pytest.raises(ValueError, match="size_px"):
        render_frame(make_scene(), 4)


def test_scene_validation_names_field():
    with pytest.raises(ValueError, match="RenderScene.goals"):
        make_scene(goals=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="RenderScene.edges"):
        make_scene(edges=np.array([[0], [5]]))
    with pytest.raises(ValueError, match="RenderScene.lidar_ranges"):
        make_scene(lidar_robot=0, lidar_ranges=None)
    with pytest.raises(ValueError, match="RenderScene.lidar_robot"):
        make_scene(lidar_robot=7, lidar_ranges=np.ones(8))


def test_many_robots_obstacles_no_error():
    rng = np.random.default_rng(0)
    n, m = 15, 40
    obstacles = np.column_stack(
        [
            rng.uniform(1, 19, m),
            rng.uniform(1, 19, m),
            rng.choice([1.0, 2.0, 3.0], m),
            np.full(m, 0.5),
            rng.uniform(0, 2 * np.pi, m),
        ]
    )
    pos = rng.uniform(1, 19, (n, 2))
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    src, dst = np.nonzero((d < 5) & (d > 0))
    scene = RenderScene(
        arena_size=W,
        obstacles=obstacles,
        robot_radius=0.2,
        positions=pos,
        goals=rng.uniform(1, 19, (n, 2)),
        active=np.arange(n) >= 3,
        reached=np.arange(n) < 2,
        edges=np.stack([src, dst]),
        lidar_robot=4,
        lidar_ranges=rng.uniform(0.5, 5.0, 360),
        trajectories=[pos[i] + rng.normal(0, 0.3, (20, 2)).cumsum(0) for i in range(n)],
        step=42,
        title="complex-random",
    )
    frame = render_frame(scene)
    assert frame.shape == (512, 512, 3)


def _frames(k: int, size: int = 32) -> list[np.ndarray]:
    frames = []
    for i in range(k):
        f = np.full((size, size, 3), 255, dtype=np.uint8)
        f[i * 4 : i * 4 + 4, :, :] = (200, 30, 30)
        frames.append(f)
    return frames


def test_save_gif_round_trip(tmp_path):
    import imageio.v3 as iio

    path = save_gif(_frames(5, 40), tmp_path / "sub" / "dir" / "ep.gif", fps=10)
    assert path.exists() and path.parent.name == "dir"
    with Image.open(path) as im:
        assert im.n_frames == 5
        assert im.size == (40, 40)
        assert im.info.get("loop") == 0
        assert im.info.get("duration") == 100
    back = iio.imread(path, index=None)
    assert back.shape[0] == 5 and back.shape[1:3] == (40, 40)
    assert not list(path.parent.glob("*.tmp"))


def test_save_gif_of_rendered_frames(tmp_path):
    frames = [render_frame(make_scene(step=t), 64) for t in range(3)]
    path = save_gif(frames, str(tmp_path / "render.gif"))
    with Image.open(path) as im:
        assert im.n_frames == 3 and im.size == (64, 64)


def test_save_gif_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="frames"):
        save_gif([], tmp_path / "a.gif")
    with pytest.raises(ValueError, match=r"frames\[1\].*float64"):
        save_gif([_frames(1)[0], np.zeros((32, 32, 3))], tmp_path / "a.gif")
    with pytest.raises(ValueError, match=r"frames\[0\].*shape"):
        save_gif([np.zeros((32, 32), dtype=np.uint8)], tmp_path / "a.gif")
    with pytest.raises(ValueError, match=r"frames\[1\].*shape"):
        save_gif([_frames(1)[0], _frames(1, 16)[0]], tmp_path / "a.gif")
    with pytest.raises(ValueError, match="fps"):
        save_gif(_frames(2), tmp_path / "a.gif", fps=0)
    assert not (tmp_path / "a.gif").exists()


def test_human_viewer_without_matplotlib(monkeypatch):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    with pytest.raises(ImportError, match=r"pip install mrpp-geognn\[human\]"):
        HumanViewer()


class _FakeFigure:
    number = 1

    def __init__(self):
        self.canvas = types.SimpleNamespace(draw_idle=lambda: None)

    def tight_layout(self, pad=0):
        pass


class _FakeAxes:
    def __init__(self, log):
        self.log = log

    def set_axis_off(self):
        pass

    def imshow(self, frame):
        self.log.append("imshow")
        return types.SimpleNamespace(set_data=lambda f: self.log.append("set_data"))


def test_human_viewer_show_and_close_with_stub_matplotlib(monkeypatch):
    log: list[str] = []
    open_figs: set[int] = set()
    pyplot = types.ModuleType("matplotlib.pyplot")

    def subplots(num=None):
        open_figs.add(1)
        log.append("subplots")
        return _FakeFigure(), _FakeAxes(log)

    pyplot.ion = lambda: None
    pyplot.subplots = subplots
    pyplot.pause = lambda s: None
    pyplot.fignum_exists = lambda num: num in open_figs
    pyplot.close = lambda fig: (open_figs.discard(1), log.append("close"))
    mpl = types.ModuleType("matplotlib")
    mpl.pyplot = pyplot
    monkeypatch.setitem(sys.modules, "matplotlib", mpl)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", pyplot)

    viewer = HumanViewer()
    frame = render_frame(make_scene(), 64)
    viewer.show(frame)
    viewer.show(frame)
    assert log == ["subplots", "imshow", "set_data"]
    viewer.close()
    viewer.close()
    assert log.count("close") == 1
    viewer.show(frame)  # reopens a window
    assert log[-2:] == ["subplots", "imshow"]
    with pytest.raises(ValueError):
        viewer.show(frame.astype(np.float32))
