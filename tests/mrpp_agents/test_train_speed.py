"""How BC training steps run (channels-last, threads, autocast, one loader for every
epoch): the same run up to float rounding, clear errors, settings restored."""

from __future__ import annotations

import json
import os
from dataclasses import replace

import pytest

torch = pytest.importorskip("torch")

import mrpp_env  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.steps import EpochLoader as _EpochLoader  # noqa: E402
from mrpp_agents.bc.steps import StepRuntime  # noqa: E402
from mrpp_agents.bc.steps import epoch_batches as _epoch_batches  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.data.loading import TeamSnapshotDataset  # noqa: E402
from mrpp_agents.nn import PolicyNet  # noqa: E402
from mrpp_agents.runs.rundir import ResumeError  # noqa: E402
from mrpp_env.datasets import generate_dataset  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    generate_dataset(
        "simple-grid",
        24,
        root,
        base_config=mrpp_env.EnvConfig(n_robots=4, n_obstacles=6),
        snapshots_per_shard=6,
        progress=False,
    )
    return root


def _weights(run):
    return torch.load(run / "last.pt", weights_only=True)["model"]


def _gradients(batch, cfg: TrainConfig, dtype: torch.dtype) -> dict[str, torch.Tensor]:
    torch.manual_seed(0)
    net = PolicyNet("cnn").train().to(dtype)
    runtime = StepRuntime(net, cfg, torch.device("cpu"))
    moved = runtime.batch(batch)
    moved = replace(moved, local_map=moved.local_map.to(dtype))
    assert moved.local_map.is_contiguous(memory_format=torch.channels_last) == cfg.channels_last
    torch.nn.functional.cross_entropy(runtime.logits(moved), moved.labels).backward()
    return {k: p.grad.double() for k, p in net.named_parameters()}


def test_channels_last_computes_the_same_step(data) -> None:
    batch = next(iter(_EpochLoader(TeamSnapshotDataset(data, "train"), TrainConfig()).epoch(0)))
    exact = _gradients(batch, TrainConfig(), torch.float64)
    layout = _gradients(batch, TrainConfig(channels_last=True), torch.float64)
    for k, g in exact.items():  # the same arithmetic: equal in float64
        assert torch.allclose(g, layout[k], rtol=1e-9, atol=1e-12), k
    # in float32, the documented precision (module docstring of mrpp_agents.bc.train)
    default = _gradients(batch, TrainConfig(), torch.float32)
    fast = _gradients(batch, TrainConfig(channels_last=True), torch.float32)
    for k, g in exact.items():
        scale = float(g.abs().max())
        assert float((default[k] - g).abs().max()) <= 1e-3 * scale, k
        assert float((fast[k] - g).abs().max()) <= 0.2 * scale, k


def test_fast_settings_are_recorded_restored_and_deterministic(data, tmp_path) -> None:
    fast = TrainConfig(epochs=2, iterations=3, batch_size=4, seed=3, threads=1, channels_last=True)
    threads = torch.get_num_threads()
    train("cnn", data, tmp_path / "a", config=fast, progress=False)
    assert torch.get_num_threads() == threads  # restored
    train("cnn", data, tmp_path / "b", config=fast, progress=False)
    wa, wb = _weights(tmp_path / "a"), _weights(tmp_path / "b")
    for k, v in wa.items():
        assert torch.equal(v, wb[k]), k
    stored = json.loads((tmp_path / "a" / "config.json").read_text())["training"]
    assert (stored["threads"], stored["channels_last"]) == (1, True)
    # a resume may change the threads (same results up to rounding), not the layout
    longer = replace(fast, epochs=3, threads=2)
    train("cnn", data, tmp_path / "a", config=longer, resume=True, progress=False)
    with pytest.raises(ResumeError, match="channels_last"):
        train(
            "cnn",
            data,
            tmp_path / "a",
            config=replace(longer, channels_last=False),
            resume=True,
            progress=False,
        )


def test_one_loader_for_every_epoch_gives_the_fresh_loaders_batches(data) -> None:
    dataset = TeamSnapshotDataset(data, "train")
    for workers in (0, 1):
        cfg = TrainConfig(iterations=5, batch_size=3, seed=2, num_workers=workers)
        loader = _EpochLoader(dataset, cfg)
        for epoch in (0, 1, 2):
            got = list(loader.epoch(epoch))
            want = list(_epoch_batches(dataset, cfg, epoch))
            assert len(got) == len(want) == 5
            for g, w in zip(got, want, strict=True):
                assert torch.equal(g.labels, w.labels)
                assert torch.equal(g.local_map, w.local_map)
        first = [b.labels for b in _EpochLoader(dataset, cfg).epoch(0)]
        second = [b.labels for b in _EpochLoader(dataset, cfg).epoch(1)]
        assert any(not torch.equal(x, y) for x, y in zip(first, second, strict=True))


def test_amp_on_cpu_runs_the_forward_in_bfloat16(data) -> None:
    dataset = TeamSnapshotDataset(data, "train")
    cfg = TrainConfig(batch_size=4, amp=True)
    batch = next(iter(_EpochLoader(dataset, cfg).epoch(0)))
    torch.manual_seed(0)
    net = PolicyNet("cnn").eval()
    exact = StepRuntime(net, TrainConfig(), torch.device("cpu"))
    bf16 = StepRuntime(net, cfg, torch.device("cpu"))
    with torch.no_grad():
        a = exact.logits(exact.batch(batch))
        b = bf16.logits(bf16.batch(batch))
    assert a.dtype == b.dtype == torch.float32
    assert not torch.equal(a, b)  # the autocast really ran
    assert torch.allclose(a, b, atol=0.1)


@pytest.mark.parametrize("native", [False, True])
def test_amp_on_a_cpu_without_native_bfloat16_warns(native, monkeypatch) -> None:
    """bfloat16 autocast is emulated without AVX512-BF16/AMX (13x slower measured): the
    run says so; with native support, or with amp off, it says nothing."""
    import warnings

    from mrpp_agents.bc import steps

    monkeypatch.setattr(steps, "cpu_has_native_bfloat16", lambda: native)
    net = PolicyNet("cnn")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        StepRuntime(net, TrainConfig(amp=True), torch.device("cpu"))
        StepRuntime(net, TrainConfig(amp=False), torch.device("cpu"))
    messages = [str(w.message) for w in caught if issubclass(w.category, RuntimeWarning)]
    assert len(messages) == (0 if native else 1)
    assert all("without native bfloat16" in m and "--amp off" in m for m in messages)


def test_speed_settings_are_checked() -> None:
    with pytest.raises(ValueError, match="threads"):
        TrainConfig(threads=-1)
    with pytest.raises(ValueError, match="channels_last"):
        TrainConfig(channels_last="yes")
    with pytest.raises(ValueError, match="amp"):
        TrainConfig(amp=1)
    cfg = TrainConfig.from_json({"epochs": 3})  # a config.json from before the fields
    assert (cfg.channels_last, cfg.threads, cfg.amp, cfg.compile) == (False, 0, False, False)


def test_mrpp_command_sets_a_passive_openmp_wait_policy(monkeypatch, capsys) -> None:
    from mrpp_agents import cli

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    assert cli.main(["train", "--help"]) == 0

    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE"
    monkeypatch.setenv("OMP_WAIT_POLICY", "ACTIVE")
    assert cli.main(["train", "--help"]) == 0
    assert os.environ["OMP_WAIT_POLICY"] == "ACTIVE"
