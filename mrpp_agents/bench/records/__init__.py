"""Typed records of the bench harness's cells, one frozen class per kind (:mod:`.base`).

=========================  =======  ==========================================
class                      kind     cell
=========================  =======  ==========================================
:class:`DataRecord`        data     generate one expert data set
:class:`TrainRecord`       train    one behaviour-cloning run (Table I / III)
:class:`RolloutRecord`     rollout  one policy in closed loop (Table II / III)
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
from mrpp_agents.bench.records.data import DataRecord
from mrpp_agents.bench.records.rollout import EXPERT, Estimate, RolloutRecord, Summary
from mrpp_agents.bench.records.speed import SpeedRecord
from mrpp_agents.bench.records.train import TrainRecord

__all__ = [
    "EXPERT",
    "LOG_TAIL_LINES",
    "RECORD_KINDS",
    "STATUSES",
    "CellError",
    "CellRecord",
    "DataRecord",
    "Estimate",
    "RecordError",
    "RolloutRecord",
    "RunContext",
    "SpeedRecord",
    "Summary",
    "TrainRecord",
    "read_record",
    "record_from_json",
    "upgrade_legacy_record",
]
