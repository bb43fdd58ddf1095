"""One way to validate configuration values, shared by every config of the project.

Every check raises :class:`ValueError` with the same message shape, naming the owner
(the config class), the field, what is allowed and the value it got::

    >>> check_int("EnvConfig", "n_robots", 0, 1)
    Traceback (most recent call last):
    ...
    ValueError: EnvConfig.n_robots must be an integer >= 1, got 0

``bool`` is never accepted where a number is asked for (``True`` is an ``int`` in
Python, but ``n_robots=True`` is a mistake). These helpers live in the light package
(no torch) so that :class:`mrpp_env.EnvConfig`, ``mrpp_agents.train.TrainConfig`` and
``mrpp_agents.rl.FinetuneConfig`` all use them.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable
from typing import Any, NoReturn

__all__ = [
    "check_bool",
    "check_choice",
    "check_float",
    "check_int",
    "check_int_tuple",
    "fail",
    "from_fields",
    "is_integer",
    "is_number",
]


def fail(owner: str, name: str, requirement: str, value: Any) -> NoReturn:
    """Raise ``ValueError("{owner}.{name} must be {requirement}, got {value!r}")``."""
    raise ValueError(f"{owner}.{name} must be {requirement}, got {value!r}")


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
    low: float = 0.0,
    *,
    strict: bool = True,
    high: float | None = None,
) -> None:
    """``value`` must be a finite number ``> low`` (``>= low`` when not ``strict``) and
    ``<= high`` when ``high`` is given."""
    ok = is_number(value) and math.isfinite(value) and (value > low if strict else value >= low)
    if ok and high is not None:
        ok = value <= high
    if not ok:
        bound = f"{'>' if strict else '>='} {low}" + ("" if high is None else f" and <= {high}")
        fail(owner, name, f"a finite number {bound}", value)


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
