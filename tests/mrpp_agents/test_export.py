"""Per-robot ONNX export (mrpp_agents.export): every network's stages equal PolicyNet,
the reference loop, robots without neighbours, and the missing-extra message."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mrpp_agents.nn import NETWORKS, PolicyNet  # noqa: E402


def _net(name: str, hops: int = 2) -> PolicyNet:
    torch.manual_seed(0)
    net = PolicyNet(name, hops=hops, features=32, map_size=16)
    with torch.no_grad():  # trained-like BatchNorm statistics, so eval mode matters
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5)
                m.running_var.uniform_(0.5, 2.0)
    return net.eval()


@pytest.mark.parametrize("name", NETWORKS)
def test_exported_stages_equal_the_network(name, tmp_path) -> None:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from mrpp_agents.export import RobotRuntime, _random_team, export_network

    net = _net(name)
    result = export_network(net, tmp_path)
    hops = [] if name == "cnn" else ["hop0_receive.onnx", "hop0_send.onnx"]
    hops += [] if name == "cnn" else ["hop1_receive.onnx", "hop1_send.onnx"]
    assert set(result.files) == {"encode.onnx", "decide.onnx", "manifest.json", *hops}
    assert result.error <= 1e-5
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["model"] == net.config() and manifest["check"]["error"] == result.error

    # a bigger team: robots with 0 .. several in-neighbours
    runtime = RobotRuntime(tmp_path)
    maps, edge_index, edge_attr = _random_team(net, 9, seed=3)
    assert torch.bincount(edge_index[1], minlength=9).max() >= 2
    with torch.no_grad():
        want = net(maps, edge_index, edge_attr).numpy()
    got = runtime.team_logits(maps.numpy(), edge_index.numpy(), edge_attr.numpy())
    assert np.abs(got - want).max() <= 1e-5 * max(1.0, np.abs(want).max())

    # one robot alone: what it computes with nobody heard equals the network on it
    heard = [
        (np.zeros((0, h["message_channels"]), np.float32), np.zeros((0, 2), np.float32))
        for h in manifest["stages"]["hops"]
    ]
    alone, sent = runtime.robot_logits(maps[0].numpy(), heard)
    with torch.no_grad():
        ref = net(maps[:1], torch.zeros(2, 0, dtype=torch.long), torch.zeros(0, 2))[0].numpy()
    assert np.allclose(alone, ref, atol=1e-5) and len(sent) == net.hops


def test_export_of_a_run_through_the_command(tmp_path, capsys) -> None:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from mrpp_agents import cli

    assert cli.main(["export", "--policy", "cnn-pretrained", "--out", str(tmp_path)]) == 0
    assert "largest logit difference" in capsys.readouterr().out
    assert (tmp_path / "encode.onnx").is_file()


def test_missing_onnx_names_the_extra(monkeypatch, tmp_path, capsys) -> None:
    from mrpp_agents import cli
    from mrpp_agents.export import export_network

    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx now raises ImportError
    with pytest.raises(ImportError, match=r"pip install 'mrpp-geognn\[onnx\]'"):
        export_network(_net("cnn"), tmp_path)
    assert cli.main(["export", "--policy", "cnn-pretrained", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "mrpp-geognn[onnx]" in err[0]


def test_export_rejects_a_bad_policy(tmp_path, capsys) -> None:
    from mrpp_agents import cli

    assert cli.main(["export", "--policy", str(tmp_path / "none"), "--out", str(tmp_path)]) == 2
    assert "policy must be a run directory" in capsys.readouterr().err
