"""Typed records of the bench harness's cells, one frozen class per kind (:mod:`.base`).

=========================  =======  ==========================================
class                      kind     cell
=========================  =======  ==========================================
:class:`DataRecord`        data     generate one expert data set
:class:`TrainRecord`       train    one behaviour-cloning run (Table I / III)
:class:`EncoderRecord`     encoder  frozen-encoder protocol: the end-to-end CNN +
                                    its feature cache
:class:`HeadRecord`        head     frozen-encoder protocol: one head (Table I)
:class:`RuleRecord`        rule     a rule baseline scored on a test split (Table I)
:class:`DaggerRecord`      dagger   DAgger from a Table II model's best run
:class:`RolloutRecord`     rollout  one policy in closed loop (Table II / III)
:class:`CompareRecord`     compare  a paired difference between two policies
:class:`SpeedRecord`       speed    one speed benchmark (in a subprocess)
=========================  =======  ==========================================
"""

from mrpp_agents.bench.records.base import (
    LOG_TAIL_LINES,
    RECORD_KINDS,
    STATUSES,
    CellError,
    CellRecord,
    RecordError,
    RunContext,
    read_record,
    record_from_json,
    upgrade_legacy_record,
)
from mrpp_agents.bench.records.compare import CompareRecord
from mrpp_agents.bench.records.dagger import DaggerRecord
from mrpp_agents.bench.records.data import Ceiling, DataRecord
from mrpp_agents.bench.records.frozen import EncoderRecord, HeadRecord
from mrpp_agents.bench.records.rollout import EXPERT, FIXED_POLICIES, RolloutRecord
from mrpp_agents.bench.records.rule import RuleRecord
from mrpp_agents.bench.records.speed import SpeedRecord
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
    "EncoderRecord",
    "Estimate",
    "HeadRecord",
    "RecordError",
    "RolloutRecord",
    "RuleRecord",
    "RunContext",
    "SpeedRecord",
    "Summary",
    "TrainRecord",
    "read_record",
    "record_from_json",
    "upgrade_legacy_record",
]
