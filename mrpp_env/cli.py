"""The environment's own command line, and the option machinery every ``mrpp`` command uses.

Commands (``mrpp-env COMMAND`` or ``python -m mrpp_env.cli COMMAND``; the full ``mrpp``
script of :mod:`mrpp_agents.cli` has the same three, spelled the same)::

    demo            one episode of expert-driven robots: prints the metrics, writes a GIF
    generate        an expert data set (resumable: rerun the same command)
    dataset-stats   label / neighbour / distance report of a data set

This module never imports torch or :mod:`mrpp_agents`, so users of the environment alone
can run these commands.

Options come from the code, not from a second list of defaults
    Every option of a configuration object (a frozen dataclass such as
    :class:`mrpp_env.EnvConfig`) or of a library function's keyword argument (such as
    :func:`mrpp_env.datasets.generate_dataset`'s ``seed``) is derived from its field or
    parameter: ``snapshots_per_world`` becomes ``--snapshots-per-world``, its type picks
    the parser, and its default is *shown* in ``--help`` but never passed: an option
    that is not given is left out, so the config / function applies its own default. A
    field added to a config appears as an option by itself. :class:`Flag` overrides the
    spelling (extra aliases such as ``--robots`` for ``n_robots``), the help text or the
    allowed values of one option.

Types → options
    ``int`` / ``float`` / ``str`` / paths: one value; ``Literal[...]`` or
    ``Flag.choices``: one of the values; ``bool``: ``on`` or ``off`` (also
    true/false/yes/no/1/0), or a bare switch when ``Flag.switch`` says which value the
    switch sets (``--resume``, ``--no-resume``); ``X | None``: also ``none``;
    ``tuple[int, ...]`` / ``tuple[float, ...]`` / ``Iterable[str]``: comma-separated;
    ``dict`` and nested config dataclasses: ``KEY=VALUE``, repeatable, the value read as
    JSON when it parses (numbers, booleans, lists), else as a string.

Errors (:func:`run_cli`)
    Exit status 0 on success; 2 on bad input, as one line ``PROG: error: ...`` that
    names the option and the value (a config's ``ValueError`` such as
    ``EnvConfig.n_robots must be ...`` is prefixed with the option it came from); 1 when
    an optional dependency is missing (one line naming the pip extra to install) or on
    a real failure (with its traceback); 130 on Ctrl-C.
"""

from __future__ import annotations

import argparse
import collections.abc
import dataclasses
import inspect
import json
import os
import re
import sys
import types
import typing
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "ENV_COMMANDS",
    "OPTIONAL_EXTRAS",
    "Command",
    "Flag",
    "Options",
    "Param",
    "build_parser",
    "dataclass_params",
    "function_params",
    "main",
    "run_cli",
]

# ----------------------------------------------------------------------------- options


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


MISSING: Any = _Missing()
"""Marks a parameter without a default (a required option)."""

TRUE_WORDS = ("on", "true", "yes", "1")
FALSE_WORDS = ("off", "false", "no", "0")


@dataclass(frozen=True)
class Param:
    """One configurable value: a dataclass field or a function parameter.

    Attributes:
        owner: the class or function name used in error messages (``"EnvConfig"``).
        name: the field / parameter name.
        annotation: its resolved type.
        default: its default value, or :data:`MISSING` when it has none.
        help: the field's ``metadata["help"]`` when the config provides one.
    """

    owner: str
    name: str
    annotation: Any
    default: Any = MISSING
    help: str | None = None

    @property
    def key(self) -> str:
        """``owner.name``, the prefix of the config's own error messages."""
        return f"{self.owner}.{self.name}"


@dataclass(frozen=True)
class Flag:
    """How one :class:`Param` appears on the command line (every part optional).

    Attributes:
        names: option strings, the first shown in errors (default ``--field-name``).
        help: one-line description (default: the field's metadata help, else
            ``Owner.field``).
        choices: allowed values (default: the ``Literal`` values, if any).
        switch: for a ``bool``: the value a bare switch sets (``--resume`` sets True,
            ``--no-resume`` False); ``None`` gives ``--name on|off``.
        required: the option must be given (default: when the parameter has no default).
        positional: a positional argument instead of an option.
        metavar: placeholder in the usage line.
        shown_default: the default shown in ``--help`` when it is not the parameter's.
        skip: leave the parameter out of the command line.
        pairs: always parse repeatable ``KEY=VALUE`` into a dict, whatever the type
            annotation says (for fields that store their mapping in another form).
    """

    names: tuple[str, ...] = ()
    help: str | None = None
    choices: tuple[Any, ...] | None = None
    switch: bool | None = None
    required: bool | None = None
    positional: bool = False
    metavar: str | None = None
    shown_default: Any = MISSING
    skip: bool = False
    pairs: bool = False


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """Repeated ``KEY=VALUE`` → dict (JSON lists become tuples: configs want tuples)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in pairs}


_PAIRS = {"type": None, "action": "append", "metavar": "KEY=VALUE"}


def dataclass_params(cls: type) -> list[Param]:
    """The fields of config dataclass ``cls`` as :class:`Param` s (defaults included)."""
    hints = typing.get_type_hints(cls)
    params = []
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        default = MISSING if f.default is dataclasses.MISSING else f.default
        if f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        help_text = f.metadata.get("help") if f.metadata else None
        params.append(Param(cls.__name__, f.name, hints.get(f.name, Any), default, help_text))
    return params


def function_params(func: Callable[..., Any], owner: str | None = None) -> list[Param]:
    """The parameters of ``func`` (keyword-able ones) as :class:`Param` s."""
    try:
        hints = typing.get_type_hints(func)
    except Exception:  # one unresolvable annotation: resolve them one by one
        hints = {}
    params = []
    for p in inspect.signature(func).parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        default = MISSING if p.default is p.empty else p.default
        annotation = hints.get(p.name, p.annotation if p.annotation is not p.empty else Any)
        if isinstance(annotation, str):
            try:
                annotation = eval(annotation, getattr(func, "__globals__", {}))  # noqa: S307
            except Exception:
                annotation = Any
        params.append(Param(owner or func.__name__, p.name, annotation, default))
    return params


def _strip_optional(annotation: Any) -> tuple[Any, bool]:
    """``(X, True)`` for ``X | None`` (several non-None members stay a union)."""
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        optional = len(args) < len(typing.get_args(annotation))
        if len(args) == 1:
            return args[0], optional
        return typing.Union[tuple(args)], optional  # noqa: UP007 - built dynamically
    return annotation, False


def _members(annotation: Any) -> tuple[Any, ...]:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return (annotation,)


def _is_path(annotation: Any) -> bool:
    return any(
        isinstance(m, type) and (issubclass(m, os.PathLike) or issubclass(m, Path))
        for m in _members(annotation)
    )


def _word(value: Any) -> str:
    """How a default is shown in ``--help``."""
    if isinstance(value, bool):
        return "on" if value else "off"
    if value is None:
        return "none"
    if isinstance(value, (tuple, list)):
        return ",".join(_word(v) for v in value) if value else "none"
    if isinstance(value, dict):
        return ",".join(f"{k}={v}" for k, v in value.items()) if value else "none"
    if dataclasses.is_dataclass(value):
        return ",".join(f"{f.name}={getattr(value, f.name)}" for f in dataclasses.fields(value))
    return str(value)


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def _float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _bool(text: str) -> bool:
    word = text.strip().lower()
    if word in TRUE_WORDS:
        return True
    if word in FALSE_WORDS:
        return False
    raise argparse.ArgumentTypeError(f"expected on or off, got {text!r}")


def _json_or_text(text: str) -> Any:
    try:
        return json.loads(text)
    except ValueError:
        return text


def key_value(text: str) -> tuple[str, Any]:
    """``"key=value"`` → ``(key, value)``; the value is read as JSON when it parses."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), _json_or_text(raw)


def _optional(convert: Callable[[str], Any]) -> Callable[[str], Any]:
    def parse(text: str) -> Any:
        return None if text.strip().lower() == "none" else convert(text)

    return parse


def _listed(convert: Callable[[str], Any], choices: tuple[Any, ...] | None) -> Callable:
    def parse(text: str) -> tuple[Any, ...]:
        values = tuple(convert(t.strip()) for t in text.split(",") if t.strip())
        if not values:
            raise argparse.ArgumentTypeError(f"expected a comma-separated list, got {text!r}")
        bad = [v for v in values if choices is not None and v not in choices]
        if bad:
            allowed = ",".join(str(c) for c in choices)
            raise argparse.ArgumentTypeError(f"{bad[0]!r} is not one of {allowed}")
        return values

    return parse


@dataclass
class _Spec:
    """argparse keywords for one option, and how to turn the parsed value into a field."""

    kwargs: dict[str, Any]
    finish: Callable[[Any], Any] = lambda v: v  # noqa: E731


def _spec(param: Param, flag: Flag) -> _Spec:
    if flag.switch is not None:
        return _Spec({"action": "store_const", "const": flag.switch})
    if flag.pairs:
        return _Spec({**_PAIRS, "type": key_value}, _pairs)
    annotation, optional = _strip_optional(param.annotation)
    if annotation is Any and param.default not in (MISSING, None):
        annotation = type(param.default)  # unannotated: the default's type
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    choices = flag.choices
    if choices is None and origin is typing.Literal:
        choices = args
    if annotation is bool:
        return _Spec({"type": _optional(_bool) if optional else _bool, "metavar": "{on,off}"})
    if annotation in (int, float) or origin is typing.Literal:
        convert = {int: _int, float: _float}.get(annotation, str)
        metavar = None if choices else {int: "N", float: "X"}.get(annotation, "TEXT")
        return _Spec(
            {
                "type": _optional(convert) if optional else convert,
                "choices": choices,
                "metavar": metavar,
            }
        )
    if (
        dataclasses.is_dataclass(annotation)
        or origin in (dict, collections.abc.Mapping)
        or (annotation in (dict, collections.abc.Mapping))
    ):
        nested = annotation if dataclasses.is_dataclass(annotation) else None

        def finish(pairs: list[tuple[str, Any]]) -> Any:
            values = _pairs(pairs)
            if nested is None:
                return values
            known = {f.name for f in dataclasses.fields(nested)}
            unknown = sorted(set(values) - known)
            if unknown:
                raise ValueError(
                    f"{nested.__name__} has no field(s) {unknown}; known fields: {sorted(known)}"
                )
            base = param.default if dataclasses.is_dataclass(param.default) else nested()
            if callable(getattr(base, "replace", None)):  # EnvConfig.replace: nested dicts
                return base.replace(**values)
            return dataclasses.replace(base, **values)

        return _Spec({**_PAIRS, "type": key_value}, finish)
    if origin in (tuple, list, collections.abc.Iterable, collections.abc.Sequence):
        item = args[0] if args else str
        convert = {int: _int, float: _float}.get(item, str)
        metavar = "A,B,..."
        return _Spec({"type": _listed(convert, choices), "metavar": metavar})
    if _is_path(annotation):
        return _Spec({"type": Path, "choices": choices, "metavar": None if choices else "PATH"})
    if annotation is str or str in _members(annotation):
        return _Spec({"type": str, "choices": choices, "metavar": None if choices else "TEXT"})
    return _Spec({"type": _json_or_text, "choices": choices, "metavar": "VALUE"})


def _escape(text: str) -> str:
    return text.replace("%", "%%")


class Options:
    """The options of one command, grouped by owner (a config class or a function).

    :meth:`add` derives options from :class:`Param` s; :meth:`given` returns, for one
    owner, only the values the user typed (``{name: value}``), so that a config or a
    function applies its own defaults to the rest. :meth:`flag_for` maps a config's
    error message to the option it came from.
    """

    def __init__(self) -> None:
        self._fields: dict[str, list[tuple[str, str, _Spec]]] = {}  # owner -> (name, dest, spec)
        self._flags: dict[str, str] = {}  # "Owner.name" -> primary option string
        self._bare: dict[str, str] = {}  # "name" -> option (messages without an owner)
        self._owners: dict[str, str] = {}  # "Owner" -> option taking KEY=VALUE of it

    def add(
        self,
        parser: argparse.ArgumentParser | argparse._ArgumentGroup,
        params: Iterable[Param],
        flags: dict[str, Flag] | None = None,
        *,
        skip: Iterable[str] = (),
    ) -> None:
        """Add one option per parameter (minus ``skip`` and ``Flag(skip=True)``)."""
        flags = flags or {}
        skip = set(skip)
        for param in params:
            flag = flags.get(param.name, Flag())
            if flag.skip or param.name in skip:
                continue
            self.add_param(parser, param, flag)

    def add_param(
        self,
        parser: argparse.ArgumentParser | argparse._ArgumentGroup,
        param: Param,
        flag: Flag = Flag(),  # noqa: B008 - a frozen value
    ) -> None:
        spec = _spec(param, flag)
        dest = f"{param.owner}:{param.name}"
        names = flag.names or (f"--{param.name.replace('_', '-')}",)
        required = param.default is MISSING if flag.required is None else flag.required
        shown = param.default if flag.shown_default is MISSING else flag.shown_default
        text = flag.help or param.help or f"{param.owner}.{param.name}"
        if spec.kwargs.get("action") == "store_const" or flag.positional:
            pass  # a switch's help says what it does; a positional has no default
        elif required:
            text += " (required)"
        elif shown is not MISSING:
            text += f" (default: {_word(shown)})"
        kwargs = {k: v for k, v in spec.kwargs.items() if v is not None}
        if flag.metavar:
            kwargs["metavar"] = flag.metavar
        if flag.positional:
            parser.add_argument(dest, help=_escape(text), **kwargs)
        else:
            parser.add_argument(
                *names,
                dest=dest,
                default=argparse.SUPPRESS,
                required=required,
                help=_escape(text),
                **kwargs,
            )
        self._fields.setdefault(param.owner, []).append((param.name, dest, spec))
        shown_name = (flag.metavar or param.name.upper()) if flag.positional else names[0]
        self._flags[param.key] = shown_name
        self._bare.setdefault(param.name, shown_name)
        if kwargs.get("metavar") == "KEY=VALUE" and dataclasses.is_dataclass(
            _strip_optional(param.annotation)[0]
        ):
            self._owners[_strip_optional(param.annotation)[0].__name__] = shown_name

    def alias_owner(self, owner: str, option: str) -> None:
        """Attribute errors of config ``owner`` (``"Owner.field ..."``) to ``option``."""
        self._owners[owner] = option

    def given(self, args: argparse.Namespace, owner: str) -> dict[str, Any]:
        """``{name: value}`` of the options of ``owner`` that were given on the command line."""
        values = vars(args)
        out = {}
        for name, dest, spec in self._fields.get(owner, []):
            if dest in values:
                out[name] = spec.finish(values[dest])
        return out

    def flag_for(self, message: str, args: argparse.Namespace | None = None) -> str | None:
        """The option a validation message is about: one whose ``Owner.field`` (or the
        config it takes ``KEY=VALUE`` of, or a bare parameter name at the start) the
        message names, else one whose given path or text value it quotes."""
        found = [(message.find(key), flag) for key, flag in self._flags.items() if key in message]
        if found:
            return min(found)[1]
        for owner, flag in self._owners.items():
            if f"{owner}." in message or message.startswith(f"{owner} "):
                return flag
        match = re.match(r"(\w+)[\s=:]", message)  # "snapshots must be ...", "policy file ..."
        if match and match.group(1) in self._bare:
            return self._bare[match.group(1)]
        quoted = []  # e.g. "/data/x/manifest.json: no manifest" quotes --data's value
        values = vars(args) if args is not None else {}
        for owner, fields in self._fields.items():
            for name, dest, _ in fields:
                value = values.get(dest)
                if isinstance(value, (str, Path)) and len(str(value)) > 1 and str(value) in message:
                    quoted.append((len(str(value)), self._flags[f"{owner}.{name}"]))
        return max(quoted)[1] if quoted else None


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


# ------------------------------------------------------------------- env's commands

DEMO_PARAMS: tuple[Param, ...] = (
    Param("demo", "seed", int, 0),
    Param("demo", "out", Path, Path("mrpp_demo.gif")),
)
"""The demo's own options (the episode seed and the GIF path) with their defaults."""

DEMO_DEFAULTS: dict[str, Any] = {"map_type": "complex"}
"""EnvConfig values of ``demo`` that differ from :class:`mrpp_env.EnvConfig`'s defaults."""

ENV_FLAGS: dict[str, Flag] = {
    "arena_size": Flag(help="side of the square arena, m"),
    "n_obstacles": Flag(names=("--obstacles", "--n-obstacles"), help="rectangular obstacles"),
    "obstacle_lengths": Flag(help="obstacle lengths drawn uniformly from, m"),
    "obstacle_width": Flag(help="obstacle width, m"),
    "map_type": Flag(help="obstacle angles: simple (0, pi/2, pi) or complex (uniform)"),
    "placement": Flag(help="starts: random in free space, or a compact grid"),
    "n_robots": Flag(names=("--robots", "--n-robots"), help="robots in the team"),
    "robot_radius": Flag(help="robot disc radius, m"),
    "placement_clearance": Flag(help="free space around starts and goals beyond the radius, m"),
    "grid_spacing": Flag(help="lattice spacing of grid placement, m"),
    "l_step": Flag(help="length of one move, m"),
    "goal_tolerance": Flag(help="distance to the goal that counts as reached, m"),
    "max_cycles": Flag(help="lifetime in steps"),
    "lidar_rays": Flag(help="lidar rays over 360 degrees"),
    "lidar_range": Flag(help="lidar range, m"),
    "r_fov": Flag(help="field-of-view radius of the local map, m"),
    "r_com": Flag(help="communication radius, m"),
    "local_map_size": Flag(help="local map cells per side"),
    "map_fov_arc": Flag(help="also draw the max-range FOV arc into map channel 0"),
    "planner": Flag(help="expert planner: exact visibility graph, or the paper's grid"),
    "planner_margin": Flag(help="expert's clearance beyond the robot radius, m"),
    "grid_resolution": Flag(help="cell size of the grid planner, m"),
    "expert_labels": Flag(help="compute the expert action of every robot each step"),
    "physics_substeps": Flag(help="pymunk substeps per step"),
    "settle_substeps": Flag(help="zero-velocity substeps that resolve contacts"),
    "max_world_attempts": Flag(help="tries to draw a world with a valid placement"),
    "reward": Flag(help="RewardConfig weight KEY=VALUE, e.g. goal=5 (repeatable)"),
}
"""Spellings and help of :class:`mrpp_env.EnvConfig` options (the rest are derived)."""


def _build_demo(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.config import EnvConfig

    options.add(
        parser, DEMO_PARAMS, {"seed": Flag(help="episode seed"), "out": Flag(help="GIF path")}
    )
    group = parser.add_argument_group("environment (mrpp_env.EnvConfig fields)")
    env_params = [
        dataclasses.replace(p, default=DEMO_DEFAULTS.get(p.name, p.default))
        for p in dataclass_params(EnvConfig)
    ]
    options.add(group, env_params, ENV_FLAGS)

    def run(args: argparse.Namespace, options: Options) -> int:
        import mrpp_env

        demo = {p.name: p.default for p in DEMO_PARAMS} | options.given(args, "demo")
        config = EnvConfig().replace(**{**DEMO_DEFAULTS, **options.given(args, "EnvConfig")})
        env = mrpp_env.parallel_env(config, render_mode="rgb_array")
        metrics, path = mrpp_env.save_episode_gif(
            env, demo["out"], seed=demo["seed"], progress=True
        )
        print(json.dumps({"seed": demo["seed"], **metrics.as_dict()}, indent=2))
        print(f"wrote {path}")
        return 0

    return run


def env_overrides_flag() -> Flag:
    """The ``--env KEY=VALUE`` option: :class:`mrpp_env.EnvConfig` fields (repeatable)."""
    return Flag(
        names=("--env",),
        help="EnvConfig override KEY=VALUE, e.g. n_robots=8 (repeatable)",
        shown_default="the EnvConfig defaults",
    )


def _build_generate(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.datasets import generate as gen

    flags = {
        "dataset": Flag(choices=tuple(sorted(gen.DATASETS)), help="which data set"),
        "snapshots": Flag(help="team snapshots in all"),
        "out": Flag(help="output folder"),
        "seed": Flag(help="master seed (the output does not depend on --workers)"),
        "workers": Flag(help="processes"),
        "source": Flag(choices=gen.SOURCES, help="fresh placements, or expert rollouts"),
        "snapshots_per_world": Flag(help="snapshots drawn from each world"),
        "snapshots_per_shard": Flag(help="upper bound of snapshots per shard file"),
        "base_config": env_overrides_flag(),
        "resume": Flag(names=("--no-resume",), switch=False, help="regenerate every shard"),
        "progress": Flag(skip=True),
    }
    options.add(parser, function_params(gen.generate_dataset, "generate_dataset"), flags)

    def run(args: argparse.Namespace, options: Options) -> int:
        from mrpp_env.datasets import generate_dataset

        kwargs = options.given(args, "generate_dataset")
        summary = generate_dataset(**kwargs, progress=True)
        print("\n".join(summary.lines()))
        return 0

    return run


def _build_dataset_stats(parser: argparse.ArgumentParser, options: Options) -> Handler:
    from mrpp_env.datasets.stats import write_report

    options.add(
        parser,
        function_params(write_report, "dataset-stats"),
        {"root": Flag(positional=True, metavar="DIR", help="data set folder")},
    )

    def run(args: argparse.Namespace, options: Options) -> int:
        paths = write_report(**options.given(args, "dataset-stats"))
        print(paths[1].read_text(), end="")
        print("wrote " + ", ".join(str(p) for p in paths))
        return 0

    return run


ENV_COMMANDS: tuple[Command, ...] = (
    Command(
        "demo",
        "run one expert episode, print its metrics, write a GIF",
        _build_demo,
        "One episode of expert-driven robots on a generated world (complex map by\n"
        "default): prints the episode metrics as JSON and writes an animated GIF.",
    ),
    Command(
        "generate",
        "generate an expert data set (rerun the same command to resume)",
        _build_generate,
        "An expert data set of team snapshots, sharded and deterministic for a seed\n"
        "whatever --workers; rerun the same command to resume an interrupted run.",
    ),
    Command(
        "dataset-stats",
        "write stats.json/.md/.png of a data set",
        _build_dataset_stats,
        "Label, neighbour and distance statistics of a data set folder.",
    ),
)
"""The commands of the light package (also part of the full ``mrpp`` script)."""


def main(argv: Sequence[str] | None = None) -> int:
    """``mrpp-env``: the environment's commands only (no torch needed)."""
    return run_cli(
        "mrpp-env",
        ENV_COMMANDS,
        argv,
        "mrpp-geognn environment tools (no torch needed). The full command line, with\n"
        "train / evaluate / finetune / bench, is the mrpp script (python -m mrpp_agents.cli).",
    )


if __name__ == "__main__":
    raise SystemExit(main())
