"""One way to validate configuration values, shared by every config of the project.

Every check raises :class:`ValueError` with the same message shape, naming the owner
(the config class), the field, what is allowed and the value it got::

    >>> check_int("EnvConfig", "n_robots", 0, 1)
    Traceback (most recent call last):
    ...
    ValueError: EnvConfig.n_robots must be an integer >= 1, got 0

``bool`` is never accepted where a number is asked for (``True`` is an ``int`` in
Python, but ``n_robots=True`` is a mistake).

A bound computed from other fields is given as a :class:`Derived` (built by
:func:`derived`), so that the message says where it comes from and the values it was
computed from; a value that is the field's default says so (the user who set only
``arena_size`` never typed it). ``EnvConfig(arena_size=0.8, robot_radius=0.1)`` raises::

    ValueError: EnvConfig.l_step must be a finite number > 0.0 and <= arena_size / 2 = 0.4
    (arena_size = 0.8), got 0.5 (its default)

(one line). These helpers live in the light package (no torch) so that :class:`mrpp_env.EnvConfig`, ``mrpp_agents.bc.config.TrainConfig`` and
``mrpp_agents.rl.FinetuneConfig`` all use them.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, NoReturn

__all__ = [
    "Derived",
    "check_bool",
    "check_choice",
    "check_float",
    "check_int",
    "check_int_tuple",
    "derived",
    "fail",
    "from_fields",
    "is_integer",
    "is_number",
]


_NO_DEFAULT: Any = object()


def fail(
    owner: str, name: str, requirement: str, value: Any, default: Any = _NO_DEFAULT
) -> NoReturn:
    """Raise ``ValueError("{owner}.{name} must be {requirement}, got {value!r}")``,
    followed by `` (its default)`` when ``value`` equals the given ``default``."""
    note = ""
    if default is not _NO_DEFAULT and type(value) is type(default) and value == default:
        note = " (its default)"
    raise ValueError(f"{owner}.{name} must be {requirement}, got {value!r}{note}")


def _number(x: float) -> str:
    """``x`` for a message: its repr, or 6 significant digits when that is long."""
    text = repr(x)
    return text if len(text) <= 10 else f"{x:.6g}"


@dataclass(frozen=True)
class Derived:
    """A bound computed from other fields: compared as ``value``, shown in messages as
    ``"{formula} = {value} ({field} = {its value}, ...)"`` (see :func:`derived`)."""

    formula: str
    value: float
    fields: tuple[tuple[str, Any], ...]

    def __str__(self) -> str:
        given = ", ".join(f"{name} = {value!r}" for name, value in self.fields)
        return f"{self.formula} = {_number(self.value)} ({given})"


def derived(formula: str, value: float, **fields: Any) -> Derived:
    """A bound ``value`` computed by ``formula`` from ``fields`` (name=value, in the order
    the message lists them), e.g. ``derived("arena_size / 4", a / 4, arena_size=a)``."""
    return Derived(formula, float(value), tuple(fields.items()))


def _bound(bound: float | Derived) -> float:
    return bound.value if isinstance(bound, Derived) else bound


def is_integer(value: Any) -> bool:
    """A Python or numpy integer that is not a bool (numpy's ``bool_`` is no integer)."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    """A real number (int or float, Python or numpy) that is not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_int(owner: str, name: str, value: Any, low: int, high: int | None = None) -> None:
    """``value`` must be an integer in ``[low, high]`` (``high=None``: no upper bound)."""
    ok = is_integer(value) and value >= low and (high is None or value <= high)
    if not ok:
        bound = f">= {low}" if high is None else f"in [{low}, {high}]"
        fail(owner, name, f"an integer {bound}", value)


def check_float(
    owner: str,
    name: str,
    value: Any,
    low: float | Derived = 0.0,
    *,
    strict: bool = True,
    high: float | Derived | None = None,
    default: Any = _NO_DEFAULT,
) -> None:
    """``value`` must be a finite number ``> low`` (``>= low`` when not ``strict``) and
    ``<= high`` when ``high`` is given; either bound may be :class:`Derived` (the message
    then shows its formula and the fields it comes from). ``default``: the field's
    default, to say so in the message when ``value`` is it."""
    lo = _bound(low)
    ok = is_number(value) and math.isfinite(value) and (value > lo if strict else value >= lo)
    if ok and high is not None:
        ok = value <= _bound(high)
    if not ok:
        bound = f"{'>' if strict else '>='} {low}" + ("" if high is None else f" and <= {high}")
        fail(owner, name, f"a finite number {bound}", value, default)


def check_choice(owner: str, name: str, value: Any, choices: Iterable[Any]) -> None:
    """``value`` must be one of ``choices``."""
    choices = tuple(choices)
    if value not in choices:
        fail(owner, name, f"one of {choices}", value)


def check_bool(owner: str, name: str, value: Any) -> None:
    """``value`` must be a ``bool``."""
    if not isinstance(value, bool):
        fail(owner, name, "a bool", value)


def check_int_tuple(owner: str, name: str, value: Any, low: int = 1) -> tuple[int, ...]:
    """``value`` must be a non-empty sequence (not a string) of integers ``>= low``;
    returns it as a tuple (JSON turns tuples into lists)."""
    if (
        isinstance(value, (str, bytes))
        or not hasattr(value, "__len__")
        or not len(value)
        or not all(is_integer(v) and v >= low for v in value)
    ):
        fail(owner, name, f"a non-empty sequence of integers >= {low}", value)
    return tuple(int(v) for v in value)


def from_fields(cls: type, data: Any) -> Any:
    """``cls(**data)`` for a dataclass read from JSON: a key that is not a field of
    ``cls`` is a ``ValueError`` naming it; fields the data predates take their defaults."""
    import dataclasses

    unknown = sorted(set(data) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise ValueError(f"{cls.__name__} has no field(s) {unknown}")
    return cls(**data)
