"""Typed records of the bench harness's cells, one frozen class per kind (:mod:`.base`).

===========================  ===========  ==========================================
class                        kind         cell
===========================  ===========  ==========================================
:class:`DataRecord`          data         generate one expert data set
:class:`TrainRecord`         train        one behaviour-cloning run (Table I / III)
:class:`EncoderRecord`       encoder      frozen-encoder protocol: the end-to-end CNN +
                                          its feature cache
:class:`HeadRecord`          head         frozen-encoder protocol: one head (Table I)
:class:`RuleRecord`          rule         a rule baseline scored on a test split (Table I)
:class:`DaggerRecord`        dagger       DAgger from a Table II model's best run
:class:`FinetuneRecord`      finetune     PPO fine-tuning of an init for one seed
:class:`RolloutRecord`       rollout      one policy in closed loop (Table II / III, the
                                          fine-tuning experiment's test worlds)
:class:`DiagnosticsRecord`   diagnostics  a DAgger run's on-policy diagnostics
:class:`CompareRecord`       compare      a paired difference between two policies
:class:`GapRecord`           gap          the SR gap to the expert a DAgger run closes
:class:`SpeedRecord`         speed        one speed benchmark (in a subprocess)
===========================  ===========  ==========================================

Module layering (no cycles): :mod:`.errors` and :mod:`.keys` are leaves; :mod:`.summary`
imports the errors, :mod:`.base` the errors, :mod:`.checks` the base and the summary,
:mod:`.store` (reading records) the checks; each kind's module imports those, never
another kind to look a record up (it declares the keys of its inputs instead).
"""

from mrpp_agents.bench.records.base import (
    RECORD_KINDS,
    STATUSES,
    CellRecord,
    RunContext,
)
from mrpp_agents.bench.records.compare import CompareRecord
from mrpp_agents.bench.records.dagger import DaggerRecord
from mrpp_agents.bench.records.data import Ceiling, DataRecord
from mrpp_agents.bench.records.diagnostics import DiagnosticsRecord
from mrpp_agents.bench.records.errors import LOG_TAIL_LINES, CellError, RecordError
from mrpp_agents.bench.records.finetune import FinetuneRecord
from mrpp_agents.bench.records.frozen import EncoderRecord, HeadRecord
from mrpp_agents.bench.records.gap import GapRecord
from mrpp_agents.bench.records.rollout import EXPERT, FIXED_POLICIES, RolloutRecord
from mrpp_agents.bench.records.rule import RuleRecord
from mrpp_agents.bench.records.speed import SpeedRecord
from mrpp_agents.bench.records.store import (
    context,
    read_record,
    record_from_json,
    upgrade_legacy_record,
)
from mrpp_agents.bench.records.summary import Estimate, Summary
from mrpp_agents.bench.records.train import TrainRecord

__all__ = [
    "EXPERT",
    "FIXED_POLICIES",
    "LOG_TAIL_LINES",
    "RECORD_KINDS",
    "STATUSES",
    "CellError",
    "Ceiling",
    "CellRecord",
    "CompareRecord",
    "DaggerRecord",
    "DataRecord",
    "DiagnosticsRecord",
    "EncoderRecord",
    "Estimate",
    "FinetuneRecord",
    "GapRecord",
    "HeadRecord",
    "RecordError",
    "RolloutRecord",
    "RuleRecord",
    "RunContext",
    "SpeedRecord",
    "Summary",
    "TrainRecord",
    "context",
    "read_record",
    "record_from_json",
    "upgrade_legacy_record",
]
