"""Diagnostics of a DAgger run (presets with ``dagger_gain``): how the learner's own
actions agree with the expert on the states it visited, and how each network fits every
round's states — the "why" of the DAgger-gain report (:mod:`mrpp_agents.bench.report.
dagger_gain`).

:func:`on_policy_diagnostics` reads one round's data set; :func:`fit_on_rounds` scores
networks on every round's states. :class:`DiagnosticsRecord` runs both on the DAgger
cell it declares as its input, with that run's ``rounds.csv``.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from mrpp_agents.bench.records import checks, keys
from mrpp_agents.bench.records.base import CellRecord, RunContext
from mrpp_env.action_metrics import Predictions
from mrpp_env.datasets.shards import read_shard

if TYPE_CHECKING:
    from mrpp_agents.bench.presets import Preset

LATE_STEP = 50
"""States at or after this env step count as "late" in the diagnostics (half the
100-step lifetime: by then the expert has brought 88 % of its teams home)."""
CROWDED_M = 0.9
"""A robot state is "crowded" when a live teammate is closer than this (2 radii + one
step: the safety layer may act on it)."""
ROUNDS = "rounds.csv"
DATA = "data"
"""``mrpp_agents.dagger``'s ``ROUNDS_FILE`` and ``DATA_DIR`` (spelled here so the
records import without torch; a test checks they agree)."""


def on_policy_diagnostics(folder: Path) -> dict[str, float]:
    """How the learner's own actions agree with the expert on the states it visited
    (one DAgger round's data set): exact and tie-aware (2 cm) accuracy and regret,
    overall, on late (step >= :data:`LATE_STEP`) and early states, on crowded and free
    states, and the share of late and crowded states; also how often the executed
    action (after the safety layer) was the label."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("learner", "executed", "label", "cost")}
    parts.update(late=[], crowded=[])
    for shard in sorted(folder.glob("train-*.shard")):
        arrays, _ = read_shard(shard)
        active = arrays["active"]
        pos = arrays["positions"]
        gap = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1)
        n = gap.shape[1]
        gap[:, np.arange(n), np.arange(n)] = np.inf
        gap = np.where(active[:, None, :], gap, np.inf).min(axis=-1)
        parts["learner"].append(arrays["learner_actions"][active])
        parts["executed"].append(arrays["executed_actions"][active])
        parts["label"].append(arrays["labels"][active])
        parts["cost"].append(arrays["costs"][active])
        parts["late"].append(np.broadcast_to(arrays["step"][:, None], active.shape)[active])
        parts["crowded"].append(gap[active] < CROWDED_M)
    learner, executed, label, cost, step, crowded = (
        np.concatenate(parts[k])
        for k in ("learner", "executed", "label", "cost", "late", "crowded")
    )
    late = step >= LATE_STEP
    hit = Predictions(
        learner.astype(int), label.astype(int), cost, np.zeros(len(label), dtype=int)
    ).per_robot()
    out = {"robot_states": int(len(label)), "late_share": float(late.mean())}
    out["crowded_share"] = float(crowded.mean())
    out["executed_is_label"] = float((executed == label).mean())
    for name, mask in (
        ("all", np.ones(len(label), dtype=bool)),
        ("early", ~late),
        ("late", late),
        ("free", ~crowded),
        ("crowded", crowded),
    ):
        for metric, values in hit.items():
            out[f"{metric}_{name}"] = float(values[mask].mean()) if mask.any() else float("nan")
    return out


def fit_on_rounds(nets: dict[str, tuple[Path, str]], folders: list[Path]) -> dict[str, Any]:
    """Accuracy of each network (``name -> (run dir, checkpoint file)``) on every
    round's states, overall and on early / late states: does training on the visited
    states fit them, and does the next policy generalise to its own new states?"""
    # lazy: torch (the records import without it)
    import torch

    from mrpp_agents.bc.steps import forward
    from mrpp_agents.data.loading import make_loader
    from mrpp_agents.runs.checkpoint import load_network

    out: dict[str, Any] = {}
    for name, (run, which) in nets.items():
        net = load_network(run, which)
        net.eval()
        out[name] = {}
        for folder in folders:
            hits, late = [], []
            with torch.no_grad():
                for batch in make_loader(folder, "train", batch_size=32, shuffle=False):
                    logits = forward(net, batch)
                    hits.append((logits.argmax(dim=1) == batch.labels).numpy())
                    late.append((batch.steps[batch.batch] >= LATE_STEP).numpy())
            hit, is_late = np.concatenate(hits), np.concatenate(late)
            out[name][folder.name] = {
                "accuracy_all": float(hit.mean()),
                "accuracy_early": float(hit[~is_late].mean()) if (~is_late).any() else None,
                "accuracy_late": float(hit[is_late].mean()) if is_late.any() else None,
            }
    return out


def read_rounds(path: Path) -> list[dict[str, str]]:
    """The rows of a DAgger run's ``rounds.csv`` (values as written)."""
    return list(csv.DictReader(path.read_text().splitlines()))


@dataclass(frozen=True, kw_only=True)
class DiagnosticsRecord(CellRecord):
    """The diagnostics of the DAgger run of (``map_type``, ``model``, ``hops``).

    Key: ``diagnostics/{map_type}/{model}/h{hops}``. Results: ``details`` (JSON text;
    an object in the record file): ``rounds`` (the run's ``rounds.csv`` rows),
    ``on_policy`` (round folder → :func:`on_policy_diagnostics`) and ``fit``
    (:func:`fit_on_rounds` of ``bc`` (the init's ``best.pt``), ``dagger_best`` and
    ``dagger_last`` on every round). Bound to (:mod:`.checks`): the run's
    ``rounds.csv``.
    """

    kind: ClassVar[str] = "diagnostics"
    stage: ClassVar[int] = 4
    report_as: ClassVar[str] = "data"
    _decoders: ClassVar[dict] = {"details": lambda d: d if isinstance(d, str) else json.dumps(d)}
    results: ClassVar[dict] = {"details": checks.json_text(), "run_dir": checks.text()}

    table: str = "table2"
    map_type: str
    model: str
    hops: int
    run_dir: str | None = None
    details: str | None = None

    @property
    def key(self) -> str:
        return keys.diagnostics(self.map_type, self.model, self.hops)

    @property
    def values(self) -> dict[str, Any]:
        """``details`` as an object."""
        return {} if self.details is None else json.loads(self.details)

    def to_json(self) -> dict[str, Any]:
        out = super().to_json()
        out["details"] = None if self.details is None else self.values
        return out

    @classmethod
    def plan(cls, preset: Preset, only: frozenset[str]) -> list[DiagnosticsRecord]:
        if preset.dagger_gain is None or "table2" not in only:
            return []
        return [
            cls(
                map_type=m,
                model=model,
                hops=preset.table2_hops if model != "cnn" else preset.hops[0],
            )  # fmt: skip
            for m in preset.eval_map_types
            for model in preset.closed_loop_models
        ]

    def inputs(self, preset: Preset) -> tuple[str, ...]:
        return (keys.dagger(self.map_type, self.model, self.hops),)

    def source_files(self, ctx: RunContext) -> list[Path]:
        return [] if self.run_dir is None else [ctx.root / self.run_dir / ROUNDS]

    def run(self, ctx: RunContext) -> DiagnosticsRecord:
        key = self.inputs(ctx.preset)[0]
        dagger = ctx.finished_input(key)
        if dagger is None:
            raise RuntimeError(f"no finished DAgger run {key}")
        run, init = ctx.root / dagger.run_dir, ctx.root / dagger.init_run
        folders = sorted((run / DATA).glob("round-*"))
        details = {
            "rounds": read_rounds(run / ROUNDS),
            "on_policy": {f.name: on_policy_diagnostics(f) for f in folders},
            "fit": fit_on_rounds(
                {
                    "bc": (init, "best.pt"),
                    "dagger_best": (run, "best.pt"),
                    "dagger_last": (run, "last.pt"),
                },
                folders,
            ),  # fmt: skip
        }
        return self.finished(run_dir=dagger.run_dir, details=json.dumps(details))
