"""The README and the documentation site stay true: their code runs, their names import,
their paths and links exist, and the figures fixed at their source match their files.

Pages: ``README.md``, ``docs/**/*.md``, ``results/*/REPORT.md``, ``results/README.md``
and ``CHANGELOG.md``. The ``mrpp ...`` commands of their shell blocks are parsed by
``tests/cross/test_cli.py::test_every_readme_command_still_parses``; this file checks
the rest (``docs/development.md`` lists what).

A Python block is executed unless the line right above its fence is
``<!-- docs-test: compile-only (why) -->``; such a block must compile and every
``mrpp_*`` name it imports must exist.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import json
import os
import pkgutil
import re
import runpy
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [
    ROOT / "README.md",
    *sorted((ROOT / "docs").rglob("*.md")),
    *sorted((ROOT / "results").glob("*/REPORT.md")),
    ROOT / "results" / "README.md",
    ROOT / "CHANGELOG.md",
]
COMPILE_ONLY = re.compile(r"^<!-- docs-test: compile-only \((.+)\) -->$")
PACKAGES = ("mrpp_env", "mrpp_agents")


def _rel(path: Path) -> str:
    return path.relative_to(ROOT).as_posix()


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    code: str
    compile_only: str | None  # the reason, when the block is marked compile-only

    def __str__(self) -> str:
        return f"{_rel(self.page)}:{self.line}"


def _blocks(page: Path) -> list[Block]:
    blocks, body, start, lang, marker = [], None, 0, "", None
    lines = page.read_text().splitlines()
    for number, line in enumerate(lines, 1):
        if line.startswith("```"):
            if body is None:
                body, start, lang = [], number, line[3:].strip()
                above = lines[number - 2].strip() if number >= 2 else ""
                found = COMPILE_ONLY.match(above)
                marker = found.group(1) if found else None
            else:
                blocks.append(Block(page, start, lang, "\n".join(body) + "\n", marker))
                body = None
        elif body is not None:
            body.append(line)
    assert body is None, f"{_rel(page)}:{start}: unclosed code fence"
    return blocks


def _prose(page: Path) -> str:
    """``page`` without its fenced blocks."""
    text = page.read_text()
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def _python_blocks() -> list[Block]:
    return [b for page in PAGES for b in _blocks(page) if b.lang == "python"]


def _shell_lines() -> list[tuple[Block, list[str]]]:
    """Every command of a shell block (``bash``, ``sh`` or plain), continuation lines
    joined, comments dropped, ``&&`` split, as ``(block, argv)``."""
    out = []
    for page in PAGES:
        for block in _blocks(page):
            if block.lang not in ("bash", "sh", ""):
                continue
            for line in block.code.replace("\\\n", " ").splitlines():
                line = re.sub(r"(^|\s)#.*$", "", line).strip()
                for part in line.split("&&"):
                    words = part.split()
                    if words[:1] in (["python"], ["bash"], ["nice"]):
                        out.append((block, shlex.split(part)))
    return out


def _resolve(dotted: str):
    """Import the longest importable prefix of ``dotted`` and getattr the rest."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        name = ".".join(parts[:cut])
        try:
            obj = importlib.import_module(name)
        except ModuleNotFoundError as error:
            if error.name is not None and not name.startswith(error.name):
                raise  # a module that exists failed to import one of its dependencies
            continue
        for attr in parts[cut:]:
            obj = getattr(obj, attr)
        return obj
    raise ModuleNotFoundError(dotted)


# ------------------------------------------------------------------------ the README


def test_readme_is_a_front_door() -> None:
    """``# mrpp-geognn``, then exactly the two set-up commands (``.ci/run`` relies on
    the second), at most 200 lines, and a GIF under 2 MB that exists."""
    text = (ROOT / "README.md").read_text()
    lines = text.splitlines()
    assert lines[0] == "# mrpp-geognn"
    assert len(lines) <= 200, len(lines)
    first = _blocks(ROOT / "README.md")[0]
    assert first.lang == "bash" and first.code == (
        'pip install torch==2.13.0 && pip install -e ".[test]" && mrpp bench --preset smoke\n'
        'pip install torch==2.13.0 && pip install -e ".[test]" && python -m pytest -q\n'
    )
    assert "python -m pytest -q" in (ROOT / ".ci" / "run").read_text()
    gifs = re.findall(r"!\[[^\]]*\]\(([^)]+\.gif)\)", text)
    assert gifs, "the README shows no GIF"
    for gif in gifs:
        assert (ROOT / gif).stat().st_size < 2 * 2**20, gif


# ------------------------------------------------------------------------ code blocks


@pytest.mark.parametrize("block", [b for b in _python_blocks() if b.compile_only is None], ids=str)
def test_python_block_runs(block: Block, tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    exec(compile(block.code, str(block), "exec"), {"__name__": "__docs__"})


@pytest.mark.parametrize(
    "block", [b for b in _python_blocks() if b.compile_only is not None], ids=str
)
def test_compile_only_block_compiles_and_its_imports_exist(block: Block) -> None:
    assert block.compile_only.strip(), f"{block}: say why the block is not run"
    tree = ast.parse(block.code, str(block))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names = [f"{node.module}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            if name.split(".")[0] in PACKAGES:
                _resolve(name)  # raises naming the missing module or attribute


def test_there_are_python_blocks_of_both_kinds() -> None:
    blocks = _python_blocks()
    run = [str(b) for b in blocks if b.compile_only is None]
    assert any(r.startswith("README.md") for r in run), run
    assert len(blocks) - len(run) >= 3


class _Parsed(BaseException):
    """Raised by the patched ``ArgumentParser.parse_args``: the command line parsed."""


def _parse_script(script: Path, argv: list[str], monkeypatch) -> None:
    """Run ``script`` as ``__main__`` with ``argv`` until its argument parser has parsed
    them (the parser raises :class:`_Parsed` instead of returning)."""
    original = argparse.ArgumentParser.parse_args

    def parse_args(self, args=None, namespace=None):
        original(self, args, namespace)
        raise _Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_args)
    monkeypatch.setattr(sys, "argv", [str(script), *argv])
    monkeypatch.syspath_prepend(str(script.parent))  # as `python script.py` does
    for name in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):  # env_speed.py
        if name in os.environ:
            monkeypatch.setenv(name, os.environ[name])
        else:
            monkeypatch.delenv(name, raising=False)
    try:
        runpy.run_path(str(script), run_name="__main__")
    except _Parsed:
        return
    except SystemExit as error:
        raise AssertionError(f"exit status {error.code} (a bad argument?)") from error
    except ImportError as error:
        if "pip install" not in str(error):
            raise
        pytest.skip(f"{script.name} needs an optional dependency: {error}")
    raise AssertionError("the script ran without parsing its arguments")


def test_every_script_command_exists_and_parses(monkeypatch, capsys) -> None:
    """``python benchmarks/X.py ARGS`` parses with the script's own parser;
    ``python examples/X.py``, ``bash X.sh`` name existing files; ``python -m M`` imports."""
    pytest.importorskip("torch")
    commands = _shell_lines()
    assert len(commands) >= 20, len(commands)
    for block, argv in commands:
        while argv[0] == "nice":
            argv = argv[3:] if argv[1] == "-n" else argv[1:]
        where = f"{block}: {shlex.join(argv)}"
        if argv[0] == "bash":
            assert (ROOT / argv[1]).is_file(), where
        elif argv[1] == "-m":
            assert importlib.util.find_spec(argv[2]) is not None, where
        else:
            script = ROOT / argv[1]
            assert script.is_file(), where
            if script.parent.name != "benchmarks":
                continue
            source = script.read_text()
            assert "parse_args" in source or "import main" in source, where
            with monkeypatch.context() as patch:
                try:
                    _parse_script(script, argv[2:], patch)
                except pytest.skip.Exception:
                    continue  # its optional dependency is not installed (the bench extra)
                except AssertionError as error:
                    raise AssertionError(f"{where}: {error}\n{capsys.readouterr().err}") from error


# ------------------------------------------------------------------------ the API pages


def _directives() -> list[tuple[Path, str]]:
    out = []
    for page in sorted((ROOT / "docs" / "api").glob("*.md")):
        for line in page.read_text().splitlines():
            if line.startswith(":::"):
                out.append((page, line[3:].strip()))
    return out


def test_every_api_directive_imports() -> None:
    directives = _directives()
    assert len(directives) >= 40, len(directives)
    for page, name in directives:
        try:
            _resolve(name)
        except Exception as error:
            raise AssertionError(f"{_rel(page)}: ::: {name}: {error!r}") from error


def test_every_public_module_under_the_packages_has_an_api_entry() -> None:
    documented = {name for _, name in _directives()}
    for package in PACKAGES:
        module = importlib.import_module(package)
        assert package in documented
        for info in pkgutil.iter_modules(module.__path__):
            if not info.name.startswith("_"):
                assert f"{package}.{info.name}" in documented, f"{package}.{info.name}"


# ------------------------------------------------------------------------ names, paths, links

NAME = re.compile(r"`((?:mrpp_env|mrpp_agents)(?:\.[A-Za-z_]\w*)*)`")
PATH = re.compile(r"`((?:mrpp_env|mrpp_agents|benchmarks|examples|results|tests|docs)/[^`\s<>…]*)`")


CURRENT = [page for page in PAGES if page.name != "CHANGELOG.md"]  # it names old paths too


def test_every_module_name_in_the_prose_imports() -> None:
    """A dotted ``mrpp_env...`` / ``mrpp_agents...`` name in a code span resolves."""
    seen = 0
    for page in CURRENT:
        for name in sorted(set(NAME.findall(_prose(page)))):
            seen += 1
            try:
                _resolve(name)
            except Exception as error:
                raise AssertionError(f"{_rel(page)}: `{name}`: {error!r}") from error
    assert seen >= 80, seen


def _expand(pattern: str) -> list[str]:
    """``a/{x,y}_z`` -> ``a/x_z``, ``a/y_z`` (one level of braces, repeated)."""
    found = re.search(r"\{([^{}]*)\}", pattern)
    if not found:
        return [pattern]
    out = []
    for choice in found.group(1).split(","):
        out += _expand(pattern[: found.start()] + choice + pattern[found.end() :])
    return out


def test_every_repository_path_in_the_prose_exists() -> None:
    """``mrpp_env/...``, ``benchmarks/...``, ``results/...`` (globs and ``{a,b}``
    allowed) written in code spans exist."""
    seen = 0
    for page in CURRENT:
        for written in sorted(set(PATH.findall(_prose(page)))):
            for path in _expand(written.rstrip(".,;:")):
                seen += 1
                assert list(ROOT.glob(path.rstrip("/"))), f"{_rel(page)}: `{written}`"
    assert seen >= 60, seen


LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def _links() -> list[tuple[Path, str]]:
    return [(page, target) for page in PAGES for target in LINK.findall(_prose(page))]


def test_every_relative_link_points_to_an_existing_file() -> None:
    checked = 0
    for page, target in _links():
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue
        path = target.split("#")[0]
        checked += 1
        assert (page.parent / path).exists(), f"{_rel(page)}: ({target})"
    assert checked >= 60, checked


def test_every_link_anchor_into_a_page_exists() -> None:
    """``page.md#anchor`` names a heading of that page (the site's slugs)."""
    toc = pytest.importorskip("markdown.extensions.toc")
    for page, target in _links():
        if re.match(r"^[a-z]+:", target) or "#" not in target:
            continue
        path, anchor = target.split("#", 1)
        linked = (page.parent / path) if path else page
        headings = re.findall(r"^#+\s+(.*?)\s*$", _prose(linked), flags=re.M)
        slugs = {toc.slugify(re.sub(r"[`*]", "", h), "-") for h in headings}
        assert anchor in slugs, f"{_rel(page)}: ({target}) not in {sorted(slugs)}"


# ------------------------------------------------------------------------ figures at their source


def _report(name: str) -> str:
    return re.sub(r"\s+", " ", (ROOT / "results" / name / "REPORT.md").read_text())


def test_quick_ft_range_against_greedy_safe_is_the_files() -> None:
    """The ``quick`` report's "FT ... worse than the rule's" range is min..max of the
    closed-loop FT (reached) differences against greedy-safe in ``tables.md``."""
    rows = re.findall(
        r"^\| (?:simple|complex) \| [^|]+ \| greedy-safe \|(?:[^|]*\|){2}\s*([^|]+?)\s*\|",
        (ROOT / "results" / "quick" / "tables.md").read_text(),
        flags=re.M,
    )
    assert len(rows) == 10, rows
    values = sorted(rows, key=lambda cell: float(cell.split()[0]))
    report = _report("quick")
    assert f"{values[0]} (" in report and f"{values[-1]} (" in report, (values[0], values[-1])


def test_cpu_preset_time_is_the_records_sum_and_a_lower_bound() -> None:
    cells = json.loads((ROOT / "results" / "cpu" / "results.json").read_text())["cells"]
    minutes = sum(cell["seconds"] for cell in cells) / 60
    hours, rest = divmod(round(minutes / 2), 60)
    report = _report("cpu")
    assert f"{minutes:.1f} min" in report
    assert f"**{hours} h {rest} min**, is a lower-bound estimate" in report
    assert "Within the 2.5 h target" not in report


def test_neighbour_signal_figures_are_the_files() -> None:
    report = _report("neighbour_signal")
    folder = ROOT / "results" / "neighbour_signal"
    for name in ("neighbour_signal.json", "first_release.json", "trained_30_snapshots.json"):
        data = json.loads((folder / name).read_text())
        for run in data["runs"]:
            assert f"{run['eval']:.3f}" in report, (name, run)
            assert f"{100 * run['decisions_changed']:.1f} %" in report, (name, run)
    for row in json.loads((folder / "neighbour_signal.json").read_text())["init"]:
        if row["hops"] == 2:
            assert f"{row['eval']:.3f}" in report, row
