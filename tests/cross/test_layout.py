"""The house rules of the source tree (issue 27): every Python file is at most
:data:`MAX_LINES` lines, neither package has an import cycle (function-local imports
count), and the environment imports without torch. The layering between subpackages is
``.importlinter``'s (``lint-imports`` in ``.ci/run``)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

MAX_LINES = 500
"""No module, test or benchmark over 500 lines."""


def _tracked_python_files() -> list[Path]:
    listed = subprocess.run(
        ["git", "ls-files", "*.py"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    return [ROOT / f for f in listed if (ROOT / f).is_file()]


def test_every_python_file_is_within_the_size_target() -> None:
    files = _tracked_python_files()
    assert len(files) > 100  # the whole tree, not a sample
    sizes = {str(f.relative_to(ROOT)): len(f.read_text().splitlines()) for f in files}
    assert {f: n for f, n in sizes.items() if n > MAX_LINES} == {}


def import_cycles(package: str) -> list[list[str]]:
    """Cycles among ``package``'s modules (a depth-first search over grimp's import
    graph, which counts function-local imports): empty iff the graph is acyclic."""
    grimp = pytest.importorskip("grimp")  # installed with import-linter (the test extra)
    graph = grimp.build_graph(package)
    state: dict[str, int] = {}
    stack: list[str] = []
    cycles: list[list[str]] = []

    def visit(module: str) -> None:
        state[module] = 1
        stack.append(module)
        for target in sorted(graph.find_modules_directly_imported_by(module)):
            if not (target == package or target.startswith(package + ".")):
                continue
            if state.get(target) == 1:
                cycles.append([*stack[stack.index(target) :], target])
            elif target not in state:
                visit(target)
        stack.pop()
        state[module] = 2

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for module in sorted(graph.modules):
        if module not in state:
            visit(module)
    return cycles


@pytest.mark.parametrize("package", ["mrpp_env", "mrpp_agents"])
def test_no_import_cycles(package: str) -> None:
    assert import_cycles(package) == []


def test_the_cycle_finder_finds_a_cycle(tmp_path, monkeypatch) -> None:
    """The check can fail: a two-module cycle written to a temporary package is found."""
    pkg = tmp_path / "cyclic_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("def f():\n    from cyclic_pkg import b\n")
    (pkg / "b.py").write_text("import cyclic_pkg.a\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert import_cycles("cyclic_pkg") == [["cyclic_pkg.a", "cyclic_pkg.b", "cyclic_pkg.a"]]


def test_every_env_module_imports_without_torch_or_the_agents_package() -> None:
    modules = sorted(
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in (ROOT / "mrpp_env").rglob("*.py")
        if p.name != "__main__.py"
    )
    code = (
        "import sys\nsys.modules['torch'] = None\n"
        + "".join(f"import {m}\n" for m in modules)
        + "assert not [m for m in sys.modules if m.startswith('mrpp_agents')]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_public_names_import_and_none_shadows_a_subpackage() -> None:
    """``mrpp_agents.__all__`` is the package's public API: every name imports, and none
    is also a subpackage's name (a lazily cached function ``dagger`` would replace the
    ``mrpp_agents.dagger`` package for every later ``from mrpp_agents import dagger``)."""
    pytest.importorskip("torch")
    import importlib
    import pkgutil

    import mrpp_agents

    subpackages = {m.name for m in pkgutil.iter_modules(mrpp_agents.__path__)}
    assert not set(mrpp_agents.__all__) & subpackages
    for name in mrpp_agents.__all__:
        assert getattr(mrpp_agents, name) is not None
    assert importlib.import_module("mrpp_agents.dagger").__name__ == "mrpp_agents.dagger"
