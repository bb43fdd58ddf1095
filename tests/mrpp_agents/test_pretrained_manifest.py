"""The shipped checkpoints' manifest names the harness cells that trained them."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from mrpp_agents.bench.records.train import TrainRecord  # noqa: E402
from mrpp_agents.policies.pretrained import PRETRAINED, _manifest  # noqa: E402


def test_manifest_cells_are_the_harness_keys_of_the_quick_table1_runs() -> None:
    manifest = _manifest()
    assert set(manifest) == {"cnn-pretrained", "geognn-pretrained"}
    for name, entry in manifest.items():
        model = name.removesuffix("-pretrained")
        cell = TrainRecord(table="table1", dataset="simple-random", model=model, hops=2, seed=0)
        assert entry == {"preset": "quick", "cell": cell.key}
        assert PRETRAINED[name] == cell.key
