"""How every cell kind spells its key, in one leaf module.

A record names the cells it reads by their keys (:meth:`~.base.CellRecord.inputs`) and
the harness resolves them (:func:`~.store.context`), so no record module imports
another kind to look a record up: both sides spell the key here. ``cells/<key>.json``
holds a cell's record and ``runs/<key>`` its run directory.

=====================================================  ===================================
key                                                    cell
=====================================================  ===================================
``data/{dataset}``                                     a data set
``{table}/{dataset}/{model}[-{variant}]/h{hops}/s{s}``  a training run (``table1`` /
                                                       ``table3``; a frozen-encoder head)
``encoder/{dataset}``                                  a frozen-encoder protocol's CNN
``table1/{dataset}/{rule}``                            a rule baseline, open loop
``dagger/{map_type}/{model}/h{hops}``                  a DAgger run
``finetune/s{seed}``                                   a PPO fine-tuning run
``{table}/{map_type}/{policy}[...]``                   closed loop (:func:`rollout`)
``compare/{table}/{where}/{cand}--vs--{base}``         a paired difference
``gap/{map_type}/{model}/h{hops}[...]``                a DAgger row's SR gap closed
``diagnostics/{map_type}/{model}/h{hops}``             a DAgger run's diagnostics
``speed/{name}``                                       a speed benchmark
=====================================================  ===================================

A comparison names each side by a *subject* (:func:`subject`, :func:`parse_subject`).
"""

from __future__ import annotations

from dataclasses import dataclass

EXPERT = "expert"
FIXED_POLICIES: tuple[str, ...] = (EXPERT, "greedy", "greedy-safe")
"""Policies evaluated without a training cell (the expert and the rule baselines)."""
NO_EDGES = "no-edges"
DAGGER = "dagger"
LAST = "last"
SAFETY_OFF = "safety-off"
BC = "bc"
"""The fine-tuning experiment's init policy (``preset.finetune.init``), in closed loop."""
FINETUNED = "finetuned"
"""The fine-tuning experiment's runs: subject ``s{seed}`` is one, ``finetuned`` all."""


def model_name(model: str, variant: str | None = None) -> str:
    """``model`` or ``model-variant``."""
    return model if variant is None else f"{model}-{variant}"


def data(dataset: str) -> str:
    return f"data/{dataset}"


def train(table: str, dataset: str, model: str, hops: int, seed: int, variant=None) -> str:
    return f"{table}/{dataset}/{model_name(model, variant)}/h{hops}/s{seed}"


def encoder(dataset: str) -> str:
    return f"encoder/{dataset}"


def rule(dataset: str, rule_name: str, table: str = "table1") -> str:
    return f"{table}/{dataset}/{rule_name}"


def dagger(map_type: str, model: str, hops: int) -> str:
    return f"dagger/{map_type}/{model}/h{hops}"


def finetune(seed: int) -> str:
    return f"finetune/s{seed}"


def rollout(
    table: str,
    map_type: str,
    model: str,
    hops: int | None = None,
    variant: str | None = None,
    *,
    seed: int | None = None,
    drop_edges: bool = False,
    dagger: bool = False,
    last: bool = False,
    safety: bool = True,
) -> str:
    """``{table}/{map_type}/{model}`` for a policy without hops (the expert, a rule, the
    fine-tuning init ``bc``), else ``{table}/{map_type}/{model}[-{variant}]/h{hops}``;
    then ``/s{seed}`` (one fine-tuning run), ``/dagger`` (``/dagger-last``: its last
    round) or ``/no-edges``, and ``/safety-off`` without the safety layer."""
    key = f"{table}/{map_type}/{model_name(model, variant)}"
    if hops is not None:
        key += f"/h{hops}"
    if seed is not None:
        key += f"/s{seed}"
    if dagger:
        key += f"/{DAGGER}-{LAST}" if last else f"/{DAGGER}"
    elif drop_edges:
        key += f"/{NO_EDGES}"
    return key if safety else f"{key}/{SAFETY_OFF}"


def gap(map_type: str, model: str, hops: int, last: bool = False, safety: bool = True) -> str:
    key = f"gap/{map_type}/{model}/h{hops}" + (f"/{LAST}" if last else "")
    return key if safety else f"{key}/{SAFETY_OFF}"


def diagnostics(map_type: str, model: str, hops: int) -> str:
    return f"diagnostics/{map_type}/{model}/h{hops}"


def compare(table: str, where: str, candidate: str, baseline: str) -> str:
    return f"compare/{table}/{where}/{candidate}--vs--{baseline}"


def speed(name: str) -> str:
    return f"speed/{name}"


@dataclass(frozen=True)
class Subject:
    """One side of a comparison (:func:`subject` spells it, :func:`parse_subject` reads
    it): ``model`` (a network, variant, rule or the expert; for the fine-tuning
    experiment ``bc`` or ``finetuned``), ``hops`` (``None`` for a policy without), and
    the variant flags of :func:`rollout`; ``seed``: one fine-tuning run (``None``: all)."""

    model: str
    hops: int | None = None
    drop_edges: bool = False
    dagger: bool = False
    last: bool = False
    safety: bool = True
    seed: int | None = None


def subject(
    model: str,
    hops: int | None = None,
    drop_edges: bool = False,
    dagger: bool = False,
    last: bool = False,
    safety: bool = True,
) -> str:
    """``"{model}-h{hops}"`` (a trained network at ``hops``), then ``-no-edges``,
    ``-dagger`` or ``-dagger-last``, then ``-safety-off``; ``"{model}"`` without hops (a
    rule, the expert, a Table III variant, ``bc``, ``s{seed}``, ``finetuned``)."""
    name = model if hops is None else f"{model}-h{hops}"
    if dagger:
        name += f"-{DAGGER}-{LAST}" if last else f"-{DAGGER}"
    elif drop_edges:
        name += f"-{NO_EDGES}"
    return name if safety else f"{name}-{SAFETY_OFF}"


def parse_subject(name: str) -> Subject:
    """The :class:`Subject` a name of :func:`subject` spells (``s{seed}``: one
    fine-tuning run)."""
    safety = not name.endswith(f"-{SAFETY_OFF}")
    if not safety:
        name = name[: -len(SAFETY_OFF) - 1]
    flags = {"drop_edges": False, "dagger": False, "last": False}
    for suffix, set_flags in (
        (f"-{DAGGER}-{LAST}", ("dagger", "last")),
        (f"-{DAGGER}", ("dagger",)),
        (f"-{NO_EDGES}", ("drop_edges",)),
    ):
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            flags.update(dict.fromkeys(set_flags, True))
            break
    if name[:1] == "s" and name[1:].isdigit():
        return Subject(FINETUNED, safety=safety, seed=int(name[1:]), **flags)
    model, sep, hops = name.rpartition("-h")
    if sep and hops.isdigit():
        return Subject(model, int(hops), safety=safety, **flags)
    return Subject(name, safety=safety, **flags)


__all__ = [
    "BC",
    "DAGGER",
    "EXPERT",
    "FINETUNED",
    "FIXED_POLICIES",
    "LAST",
    "NO_EDGES",
    "SAFETY_OFF",
    "Subject",
    "compare",
    "dagger",
    "data",
    "diagnostics",
    "encoder",
    "finetune",
    "gap",
    "model_name",
    "parse_subject",
    "rollout",
    "rule",
    "speed",
    "subject",
    "train",
]
