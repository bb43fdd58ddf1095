"""Options derived from the code, for every ``mrpp`` / ``mrpp-env`` command.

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
"""

from __future__ import annotations

import argparse
import collections.abc
import dataclasses
import inspect
import json
import os
import re
import types
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
