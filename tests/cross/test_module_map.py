"""The module map of the architecture pass (issue 15): modules split by responsibility keep
every name importable from the original module (the same object as in its new home), stay
under the size target, and the env-side pieces stay free of torch and ``mrpp_agents``."""

from __future__ import annotations

import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

MAX_LINES = 500
"""Issue 15's "no module over ~500 lines"."""

MOVED: dict[str, dict[str, tuple[str, ...]]] = {
    "mrpp_env.datasets.generate": {
        "mrpp_env.datasets.sources": (
            "SOURCES",
            "RolloutState",
            "policy_rollout",
            "rollout_record",
            "snapshot_builder",
            "team_record",
            "world_snapshots",
        ),
        "mrpp_env.datasets.writer": (
            "MANIFEST",
            "SPLITS",
            "finish_manifest",
            "open_dataset_folder",
            "reuse_shard",
            "shard_stats",
            "write_snapshot_shard",
        ),
    },
    "mrpp_env.env": {"mrpp_env.aec": ("MRPPAECEnv", "check_action")},
    "mrpp_env.render": {"mrpp_env.frames": ("HumanViewer", "save_gif")},
    "mrpp_env.speed.env": {
        "mrpp_env.speed.timing": (
            "THREAD_VARIABLES",
            "machine_meta",
            "pin_to_one_core",
            "profile_env",
            "time_env",
            "time_expert",
            "time_lidar",
        ),
    },
    "mrpp_agents.data": {
        "mrpp_agents.batching": ("NODE_FIELDS", "TeamBatch", "TeamSample", "collate_teams"),
    },
    "mrpp_agents.evaluate": {
        "mrpp_agents.eval_worlds": (
            "EVAL_STREAM",
            "EXPERT_NOTE",
            "build_policy",
            "evaluation_layouts",
            "run_on_layouts",
            "torch_threads",
            "wrap_safety",
        ),
        "mrpp_agents.eval_workers": ("BLOCK_MAPS", "PolicyTransferError"),
    },
    "mrpp_agents.train": {
        "mrpp_agents.train_config": ("RESUMABLE", "ModelSpec", "TrainConfig"),
        "mrpp_agents.train_steps": ("StepRuntime", "evaluate", "train_epoch"),
        "mrpp_agents.train_records": (
            "METRICS_FILE",
            "METRIC_FIELDS",
            "TEST_FILE",
            "check_same_run",
            "data_record",
            "tensorboard_writer",
        ),
    },
    "mrpp_agents.cli": {
        "mrpp_agents.cli_runs": ("DAGGER_FLAGS", "FINETUNE_FLAGS", "TRAIN_FLAGS"),
    },
    "mrpp_agents.rl.finetune": {"mrpp_agents.rl.validation": ("EVAL_COLUMNS",)},
    "mrpp_agents.nn.layers": {
        "mrpp_agents.nn.interaction": ("INITS", "InteractionLayer"),
        "mrpp_agents.nn.geognn_layer": ("EDGE_BASES", "GeoGNNLayer"),
    },
}
"""Original module -> new home -> the names that moved there."""

ALIASES: dict[str, dict[str, str]] = {
    "mrpp_agents.train": {
        "_forward": "mrpp_agents.train_steps.forward",
        "_epoch_batches": "mrpp_agents.train_steps.epoch_batches",
        "_EpochLoader": "mrpp_agents.train_steps.EpochLoader",
    },
    "mrpp_agents.evaluate": {"_Progress": "mrpp_agents.eval_workers.Progress"},
    "mrpp_agents.rl.finetune": {
        "_Run": "mrpp_agents.rl.validation._Run",
        "_TrainingBar": "mrpp_agents.rl.progress._TrainingBar",
        "_Ticking": "mrpp_agents.rl.progress._Ticking",
    },
}
"""Former private names that tests and benchmarks import from the original module."""


def _module_path(name: str) -> Path:
    return ROOT / (name.replace(".", "/") + ".py")


def _needs_torch(module: str) -> None:
    if module.startswith("mrpp_agents"):
        pytest.importorskip("torch")
    if module.startswith("mrpp_agents.rl"):
        pytest.importorskip("stable_baselines3")  # the rl extra


@pytest.mark.parametrize("old", sorted(MOVED))
def test_moved_names_import_from_the_original_module(old: str) -> None:
    _needs_torch(old)
    original = importlib.import_module(old)
    for home, names in MOVED[old].items():
        new = importlib.import_module(home)
        for name in names:
            assert getattr(original, name) is getattr(new, name), f"{old}.{name} vs {home}"
    for alias, target in ALIASES.get(old, {}).items():
        home, name = target.rsplit(".", 1)
        assert getattr(original, alias) is getattr(importlib.import_module(home), name)


def test_split_modules_are_within_the_size_target() -> None:
    modules = sorted(set(MOVED) | {home for homes in MOVED.values() for home in homes})
    sizes = {m: len(_module_path(m).read_text().splitlines()) for m in modules}
    assert {m: n for m, n in sizes.items() if n > MAX_LINES} == {}


def test_env_side_modules_load_neither_torch_nor_the_agents_package() -> None:
    env_side = [m for m in MOVED if m.startswith("mrpp_env")]
    env_side += [h for m in env_side for h in MOVED[m]]
    code = (
        "import sys\n"
        + "".join(f"import {m}\n" for m in env_side)
        + "assert 'torch' not in sys.modules, 'torch imported'\n"
        + "assert not [m for m in sys.modules if m.startswith('mrpp_agents')]\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
