"""The numba kernels: cached where possible, announced once when compiled, and free of
in-kernel allocations (which cost seconds of compilation at the first reset)."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

import mrpp_env
from mrpp_env import _jit

PACKAGE = Path(mrpp_env.__file__).resolve().parent
ROOT = PACKAGE.parent
ALLOCATORS = {"empty", "zeros", "full", "ones", "array", "empty_like", "zeros_like", "copy"}


def _kernels() -> list[tuple[Path, ast.FunctionDef]]:
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef):
                names = [ast.unparse(d) for d in node.decorator_list]
                if any("njit" in n or "jit(" in n for n in names):
                    found.append((path, node))
    return found


def test_every_kernel_uses_the_package_decorator() -> None:
    kernels = _kernels()
    assert len(kernels) >= 25
    for path, node in kernels:
        for decorator in node.decorator_list:
            assert ast.unparse(decorator).split("(")[0] == "njit", (path.name, node.name)
    for path in PACKAGE.rglob("*.py"):
        if path.name != "_jit.py":
            text = path.read_text()
            assert "numba.njit" not in text and "from numba import" not in text, path


def test_default_path_kernels_allocate_nothing() -> None:
    """Outputs and work arrays come from the caller (see mrpp_env._jit). The grid
    planner's kernels are exempt: they compile only when ``planner="grid"``."""
    checked = 0
    for path, node in _kernels():
        if path.name == "grid.py":
            continue
        checked += 1
        for call in ast.walk(node):
            if isinstance(call, ast.Call) and isinstance(call.func, ast.Attribute):
                assert call.func.attr not in ALLOCATORS, (path.name, node.name, call.func.attr)
    assert checked >= 20


def test_no_writable_cache_falls_back_to_uncached(monkeypatch) -> None:
    real = numba.njit

    def fake(*args, cache=False, **kwargs):
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x'")
        return real(*args, **kwargs)

    monkeypatch.setattr(_jit.numba, "njit", fake)
    monkeypatch.setattr(_jit, "UNCACHED", [])

    @_jit.njit
    def twice(x):
        return 2 * x

    assert twice(21) == 42
    assert [
        f"{__name__}.test_no_writable_cache_falls_back_to_uncached.<locals>.twice"
    ] == _jit.UNCACHED

    def other_error(*args, cache=False, **kwargs):
        raise RuntimeError("something else")

    monkeypatch.setattr(_jit.numba, "njit", other_error)
    with pytest.raises(RuntimeError, match="something else"):
        _jit.njit(lambda x: x)


_CHILD = """
import numpy as np
from mrpp_env.lidar import line_of_sight
print(line_of_sight(np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([0]), np.array([1]),
                    np.array([[1.0, -1.0, 1.0, 1.0]])).tolist())
"""


def _child(cache: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONPATH": str(ROOT)}
    return subprocess.run(
        [sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True
    )


def test_compile_notice_once_and_only_when_compiling(tmp_path) -> None:
    cold = _child(tmp_path)
    assert cold.stdout.strip() == "[False]"
    assert cold.stderr.count("compiling numba kernels") == 1, cold.stderr
    assert "cached for later runs" in cold.stderr
    warm = _child(tmp_path)  # same cache: loaded, not compiled
    assert warm.stdout.strip() == "[False]"
    assert "compiling" not in warm.stderr, warm.stderr


def test_kernels_give_the_reference_results_after_the_rewrite() -> None:
    """The buffer-passing kernels agree with their numpy references."""
    from mrpp_env.lidar import lidar_scan, lidar_scan_reference
    from mrpp_env.planner._free_space import (
        _boundary_crossings,
        _boundary_crossings_kernel,
        _octagon_data,
    )

    rng = np.random.default_rng(3)
    config = mrpp_env.EnvConfig(n_obstacles=60, map_type="complex")
    obstacles = mrpp_env.world.sample_obstacles(config, rng)
    segments = mrpp_env.geometry.obstacle_segments(obstacles)
    discs = rng.uniform(0, 20, (6, 2))
    np.testing.assert_allclose(
        lidar_scan(np.arange(6), discs, 0.2, segments, 97, 5.0),
        lidar_scan_reference(np.arange(6), discs, 0.2, segments, 97, 5.0),
        atol=1e-6,
    )
    polys, normals, offsets, bbox = _octagon_data(obstacles, 0.3)
    crossings = _boundary_crossings(polys, bbox, 0.3, 19.7, normals, offsets, 1e-9)
    assert crossings.shape[1] == 2 and len(crossings) > 20
    # A buffer too small still counts every point (the wrapper then regrows it).
    small = np.full((3, 2), np.nan)
    n = _boundary_crossings_kernel(polys, bbox, 0.3, 19.7, normals, offsets, 1e-9, small)
    assert n == len(crossings)
    np.testing.assert_array_equal(small, crossings[:3])


def test_cached_kernels_are_dropped_when_a_kernel_source_changes(tmp_path) -> None:
    """numba does not invalidate a cached caller when a callee in another file changes;
    refresh_cache drops the package's caches whenever any kernel source changed."""
    from mrpp_env._jit import FINGERPRINT_FILE, refresh_cache

    kernels = tmp_path / "kernels.py"
    kernels.write_text("from mrpp_env._jit import njit\n")
    (tmp_path / "plain.py").write_text("X = 1\n")
    cache = tmp_path / "sub" / "__pycache__"
    cache.mkdir(parents=True)
    stale = cache / "kernels.f-1.py311.nbi"
    stale.write_text("old")
    assert refresh_cache(tmp_path)  # no fingerprint yet: caches of unknown origin go
    assert not stale.exists()
    assert (tmp_path / "__pycache__" / FINGERPRINT_FILE).is_file()
    fresh = cache / "kernels.f-1.py311.nbc"
    fresh.write_text("new")
    assert not refresh_cache(tmp_path) and fresh.exists()  # same sources: kept
    (tmp_path / "plain.py").write_text("X = 2\n")  # a file without kernels
    assert not refresh_cache(tmp_path) and fresh.exists()
    kernels.write_text("from mrpp_env._jit import njit\n# edited\n")
    assert refresh_cache(tmp_path) and not fresh.exists()
