"""Sub-commands and their parser: :class:`Command`, :func:`build_parser`, :func:`run_cli`.

Errors (:func:`run_cli`)
    Exit status 0 on success; 2 on bad input, as one line ``PROG: error: ...`` that
    names the option and the value (a config's ``ValueError`` such as
    ``EnvConfig.n_robots must be ...`` is prefixed with the option it came from); 1 when
    an optional dependency is missing (one line naming the pip extra to install) or on
    a real failure (with its traceback); 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import sys
import typing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from mrpp_env.cli.options import Options, _escape

# ---------------------------------------------------------------------------- commands

Handler = Callable[[argparse.Namespace, Options], int]


@dataclass(frozen=True)
class Command:
    """One sub-command: its name, one-line help and a builder.

    ``build(parser, options)`` adds the command's options to ``parser`` (importing what
    they are derived from only then, so ``--help`` of one command never imports the
    dependencies of another) and returns the handler ``handler(args, options) -> exit
    status``.
    """

    name: str
    help: str
    build: Callable[[argparse.ArgumentParser, Options], Handler]
    description: str | None = None


OPTIONAL_EXTRAS: dict[str, str] = {
    "torch": "agents",
    "tensorboard": "agents",
    "stable_baselines3": "rl",
    "ray": "bench",
    "vmas": "bench",
    "matplotlib": "human",
}
"""Top-level module of an optional dependency → the ``mrpp-geognn[...]`` extra that installs it."""


class _UsageError(Exception):
    """argparse found bad input; the message is one line."""


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage dump) and exit status 2."""

    def error(self, message: str) -> typing.NoReturn:
        raise _UsageError(f"{message} (see {self.prog} --help)")


def missing_dependency(error: ImportError, prog: str, command: str | None) -> str | None:
    """One line naming the pip extra for an ``ImportError`` of an optional dependency."""
    name = (getattr(error, "name", None) or "").split(".")[0]
    where = f"{prog} {command}" if command else prog
    if name in OPTIONAL_EXTRAS:
        extra = OPTIONAL_EXTRAS[name]
        hint = f"pip install 'mrpp-geognn[{extra}]'"
        if name == "torch":
            hint = f"pip install torch==2.13.0 (the CPU build), then {hint}"
        return f"{where} needs {name}, which is not installed: {hint}"
    text = str(error)
    if "pip install" in text:  # our own lazy imports already name the extra
        return f"{where}: {' '.join(text.split())}"
    return None


def _selected(argv: Sequence[str], names: Iterable[str]) -> str | None:
    for token in argv:
        if not token.startswith("-"):
            return token if token in set(names) else None
    return None


def build_parser(
    prog: str,
    commands: Sequence[Command],
    chosen: str | None,
    options: Options,
    description: str | None = None,
) -> tuple[argparse.ArgumentParser, Handler | None]:
    """The parser of ``commands`` with the options of command ``chosen`` built (the
    others list only their one-line help), and ``chosen``'s handler."""
    parser = _Parser(
        prog=prog,
        description=description,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    handler: Handler | None = None
    for command in commands:
        cp = sub.add_parser(
            command.name,
            help=_escape(command.help),
            description=command.description or command.help,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        if command.name == chosen:
            handler = command.build(cp, options)
    return parser, handler


def run_cli(
    prog: str,
    commands: Sequence[Command],
    argv: Sequence[str] | None = None,
    description: str | None = None,
) -> int:
    """Parse ``argv`` for one of ``commands``, run it, and return the exit status.

    Only the selected command's options are built (see :class:`Command`). Errors: see
    the module docstring.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    chosen = _selected(argv, [c.name for c in commands])
    options = Options()
    args = None
    try:
        parser, handler = build_parser(prog, commands, chosen, options, description)
        try:
            args = parser.parse_args(argv)
        except SystemExit as done:  # --help
            return int(done.code or 0)
        assert handler is not None  # parse_args succeeded, so a command was chosen
        return handler(args, options)
    except _UsageError as error:
        print(f"{prog}: error: {error}", file=sys.stderr)
        return 2
    except ImportError as error:
        line = missing_dependency(error, prog, chosen)
        if line is None:
            raise
        print(f"{prog}: error: {line}", file=sys.stderr)
        return 1
    except ValueError as error:  # bad configuration: one clear line, no traceback
        text = " ".join(str(error).split())
        flag = options.flag_for(text, args)
        prefix = f"argument {flag}: " if flag and not text.startswith(flag) else ""
        print(f"{prog}: error: {prefix}{text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
