"""What happens to rendered frames: :func:`save_gif` (an animated GIF, written
atomically) and :class:`HumanViewer` (a matplotlib window, ``render_mode="human"``), with
the frame checks they share (``(H, W, 3)`` uint8 RGB arrays, e.g. from
:func:`mrpp_env.render.render_frame`). :mod:`mrpp_env.render` re-exports both names.

Only numpy and Pillow are needed; matplotlib is imported lazily, and only by
:class:`HumanViewer` (``pip install mrpp-geognn[human]``).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

__all__ = ["HumanViewer", "save_gif"]


def _check_frames(frames: Sequence[np.ndarray]) -> list[np.ndarray]:
    if isinstance(frames, np.ndarray) and frames.ndim == 4:
        frames = list(frames)
    try:
        frames = list(frames)
    except TypeError:
        raise ValueError(
            f"frames must be a sequence of (H, W, 3) uint8 arrays, got {type(frames).__name__}"
        ) from None
    if not frames:
        raise ValueError("frames must contain at least one frame, got an empty sequence")
    shape = None
    for k, frame in enumerate(frames):
        if not isinstance(frame, np.ndarray):
            raise ValueError(f"frames[{k}] must be a numpy array, got {type(frame).__name__}")
        if frame.dtype != np.uint8:
            raise ValueError(f"frames[{k}] must have dtype uint8, got dtype {frame.dtype}")
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[0] < 1 or frame.shape[1] < 1:
            raise ValueError(f"frames[{k}] must have shape (H, W, 3), got shape {frame.shape}")
        if shape is None:
            shape = frame.shape
        elif frame.shape != shape:
            raise ValueError(
                f"frames[{k}] must have the shape of frames[0] {shape}, got shape {frame.shape}"
            )
    return frames


def save_gif(frames: Sequence[np.ndarray], path: str | os.PathLike[str], fps: float = 8.0) -> Path:
    """Write ``frames`` as an animated GIF that loops forever.

    The file is written with Pillow (adaptive 256-colour palette per frame) to a
    temporary file in the target directory and then moved into place, so an
    interrupted call never leaves a half-written GIF. Parent directories are created.
    GIF delays have 10 ms granularity, so the frame delay is ``round(100/fps)`` cs.
    Identical consecutive frames are merged by Pillow into one frame of summed
    duration (the timing is preserved).

    Args:
        frames: non-empty sequence of (H, W, 3) uint8 RGB arrays, all the same shape
            (e.g. from :func:`render_frame`), or one (T, H, W, 3) uint8 array.
        path: output file (the ``.gif`` suffix is not enforced; the format is GIF).
        fps: frames per second, > 0.

    Returns:
        The path written, as a :class:`pathlib.Path`.

    Raises:
        ValueError: on empty ``frames``, a frame of the wrong type, dtype or shape, or
            a non-positive ``fps``.
    """
    frames = _check_frames(frames)
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not np.isfinite(fps):
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    if fps <= 0:
        raise ValueError(f"fps must be a finite number > 0, got {fps!r}")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    duration_ms = 10 * max(1, round(100.0 / fps))
    images = [Image.fromarray(f, mode=None) for f in frames]
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            images[0].save(
                fh,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=duration_ms,
                loop=0,
            )
        os.replace(tmp, out)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return out


class HumanViewer:
    """A matplotlib window that shows rendered frames (``render_mode="human"``).

    matplotlib is imported when the viewer is created; without it an
    :class:`ImportError` tells how to install it. The window is created on the first
    :meth:`show` and reopened if the user closed it.

    Args:
        title: window title.
        pause: seconds to let the GUI event loop run after each frame.
    """

    def __init__(self, title: str = "mrpp_env", pause: float = 1e-3) -> None:
        try:
            import matplotlib.pyplot as plt
        except ImportError as err:
            raise ImportError(
                'render_mode="human" needs matplotlib, which is not installed: '
                "pip install mrpp-geognn[human]"
            ) from err
        self._plt = plt
        self.title = title
        self.pause = float(pause)
        self._fig: Any = None
        self._image: Any = None

    def _window_open(self) -> bool:
        return self._fig is not None and self._plt.fignum_exists(self._fig.number)

    def show(self, frame: np.ndarray) -> None:
        """Display ``frame``, a (H, W, 3) uint8 RGB array, replacing the previous one."""
        (frame,) = _check_frames([frame])
        plt = self._plt
        if not self._window_open() or self._image is None:
            plt.ion()
            self._fig, ax = plt.subplots(num=self.title)
            ax.set_axis_off()
            self._fig.tight_layout(pad=0)
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        self._fig.canvas.draw_idle()
        plt.pause(self.pause)

    def close(self) -> None:
        """Close the window (safe to call more than once)."""
        if self._fig is not None:
            self._plt.close(self._fig)
        self._fig = None
        self._image = None
