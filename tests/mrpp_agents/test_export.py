"""Per-robot ONNX export (mrpp_agents.export): every network's stages equal PolicyNet,
the reference loop, robots without neighbours, and the missing-extra message; verified
exports (digests, manifest layout, paths inside the folder, nothing left by a failed
export, bad --atol / --out refused) and team_logits checking its inputs as PolicyNet."""

from __future__ import annotations

import json
import os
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


def test_export_with_the_trail_channel(tmp_path) -> None:
    """A 4-channel network (own trail) exports with (1, 4, d, d) maps and its runtime
    checks that shape as the network does."""
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from mrpp_agents.export import RobotRuntime, _random_team, export_network

    torch.manual_seed(0)
    net = PolicyNet("graphsage", hops=1, features=16, map_size=16, in_channels=4).eval()
    result = export_network(net, tmp_path)
    assert result.error <= 1e-5
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert manifest["model"]["in_channels"] == 4
    assert manifest["inputs"]["encode"]["local_map"] == [1, 4, 16, 16]
    runtime = RobotRuntime(tmp_path)
    maps, edge_index, edge_attr = _random_team(net, 5, seed=1)
    assert maps.shape[1] == 4
    with torch.no_grad():
        want = net(maps, edge_index, edge_attr).numpy()
    got = runtime.team_logits(maps.numpy(), edge_index.numpy(), edge_attr.numpy())
    assert np.abs(got - want).max() <= 1e-5 * max(1.0, np.abs(want).max())
    with pytest.raises(ValueError, match=r"local_map must have shape \(n, 4, 16, 16\)"):
        runtime.team_logits(maps[:, :3].numpy(), edge_index.numpy(), edge_attr.numpy())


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


# ------------------------------------------------------------------ verified exports
def _export_once(tmp_path_factory, seed: int, name: str):
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from mrpp_agents.export import export_network

    torch.manual_seed(seed)
    net = PolicyNet("graphsage", hops=2, features=16, map_size=16).eval()
    folder = tmp_path_factory.mktemp(name) / "export"
    export_network(net, folder)
    return net, folder


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A tiny two-hop export: (network, folder); copy the folder before editing it."""
    return _export_once(tmp_path_factory, 0, "good")


@pytest.fixture(scope="module")
def other_export(tmp_path_factory):
    return _export_once(tmp_path_factory, 1, "other")[1]


def _copy(folder, tmp_path):
    import shutil

    return shutil.copytree(folder, tmp_path / "copy")


def _edit_manifest(folder, edit) -> None:
    path = folder / "manifest.json"
    manifest = json.loads(path.read_text())
    edit(manifest)
    path.write_text(json.dumps(manifest))


def _load(folder):
    from mrpp_agents.export import RobotRuntime

    return RobotRuntime(folder)


def test_manifest_records_digests_and_the_source_checkpoint(exported, tmp_path) -> None:
    from mrpp_agents import cli
    from mrpp_agents.policies.registry import resolve_run_dir
    from mrpp_agents.runs.checkpoint import sha256_file

    out = tmp_path / "cnn"
    assert cli.main(["export", "--policy", "cnn-pretrained", "--out", str(out)]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["format"] == 2
    assert manifest["sha256"] == {n: sha256_file(out / n) for n in ("encode.onnx", "decide.onnx")}
    run = resolve_run_dir("cnn-pretrained")
    assert manifest["source"]["checkpoint_sha256"] == sha256_file(run / "best.pt")
    assert manifest["source"]["config_sha256"] == sha256_file(run / "config.json")
    assert manifest["source"]["policy"] == "cnn-pretrained"
    # over an earlier export (two hops): replaced, its hop files removed
    earlier = _copy(exported[1], tmp_path)
    assert cli.main(["export", "--policy", "cnn-pretrained", "--out", str(earlier)]) == 0
    assert sorted(os.listdir(earlier)) == ["decide.onnx", "encode.onnx", "manifest.json"]
    assert json.loads((earlier / "manifest.json").read_text())["sha256"] == manifest["sha256"]


def test_flipped_weight_bytes_in_a_stage_are_refused(exported, tmp_path) -> None:
    from mrpp_agents.export import ExportError

    folder = _copy(exported[1], tmp_path)
    data = bytearray((folder / "encode.onnx").read_bytes())
    start = len(data) // 2
    data[start : start + 1024] = bytes(b ^ 0xFF for b in data[start : start + 1024])
    (folder / "encode.onnx").write_bytes(bytes(data))
    with pytest.raises(ExportError, match=r"encode\.onnx: SHA-256 .*sha256\['encode\.onnx'\]"):
        _load(folder)


def test_a_stage_swapped_for_another_exports_is_refused(exported, other_export, tmp_path) -> None:
    import shutil

    from mrpp_agents.export import ExportError

    folder = _copy(exported[1], tmp_path)
    shutil.copyfile(other_export / "decide.onnx", folder / "decide.onnx")
    with pytest.raises(ExportError, match=r"decide\.onnx.*stages\.decide.*replaced"):
        _load(folder)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda m: m["stages"]["hops"].pop(),
            r"stages\.hops lists 1 hop\(s\), but model\.hops is 2",
        ),
        (
            lambda m: m["model"].update(hops=1),
            r"stages\.hops lists 2 hop\(s\), but model\.hops is 1",
        ),
        (lambda m: m.pop("sha256"), r"sha256 is missing"),
        (lambda m: m["sha256"].pop("hop1_send.onnx"), r"sha256 has no digest of 'hop1_send\.onnx'"),
        (lambda m: m["sha256"].update(x="0" * 64), r"sha256 lists 'x', which is no stage"),
        (
            lambda m: m["stages"]["hops"][0].update(send=3),
            r"stages\.hops\[0\]\.send must be a string",
        ),
        (lambda m: m["model"].update(features="16"), r"model\.features must be an integer"),
        (
            lambda m: m["source"].update(checkpoint_sha256="abc"),
            r"source\.checkpoint_sha256 must be",
        ),
        (
            lambda m: m["check"].update(error=1.0),
            r"check\.error 1\.0 > check\.atol .* failed its check",
        ),
        (lambda m: m.update(format=1), r"format 1, expected 2"),
        (
            lambda m: m["stages"].update(decide="encode.onnx"),
            r"stages\.decide 'encode\.onnx' is also stages\.encode",
        ),
    ],
)
def test_an_edited_manifest_is_refused(exported, tmp_path, edit, message) -> None:
    from mrpp_agents.export import ExportError

    folder = _copy(exported[1], tmp_path)
    _edit_manifest(folder, edit)
    with pytest.raises(ExportError, match=r"manifest\.json: " + message):
        _load(folder)


@pytest.mark.parametrize("where", ["outside", "absolute", "symlink"])
def test_a_stage_path_outside_the_folder_is_refused(exported, tmp_path, where) -> None:
    import shutil

    from mrpp_agents.export import ExportError

    folder = _copy(exported[1], tmp_path)
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    shutil.copyfile(folder / "encode.onnx", outside / "encode.onnx")
    if where == "symlink":  # a name inside the folder that resolves outside it
        (folder / "encode.onnx").unlink()
        (folder / "encode.onnx").symlink_to(outside / "encode.onnx")
    else:
        name = "../elsewhere/encode.onnx" if where == "outside" else str(outside / "encode.onnx")
        _edit_manifest(folder, lambda m: m["stages"].update(encode=name))
    with pytest.raises(
        ExportError, match=r"stages\.encode .*(outside the folder|inside the folder)"
    ):
        _load(folder)


def _failing_check(monkeypatch) -> None:
    """The export's check sees the ONNX logits off by 0.5."""
    from mrpp_agents.export import RobotRuntime

    team_logits = RobotRuntime.team_logits
    monkeypatch.setattr(RobotRuntime, "team_logits", lambda *args: team_logits(*args) + 0.5)


def test_a_failed_export_leaves_nothing(exported, tmp_path, monkeypatch) -> None:
    from mrpp_agents.export import ExportError, export_network

    _failing_check(monkeypatch)
    out = tmp_path / "new"
    with pytest.raises(ExportError, match=r"differ from the network by") as failed:
        export_network(exported[0], out)
    assert not out.exists() and list(tmp_path.iterdir()) == []  # no temporary folder either
    assert str(failed.value).endswith("nothing was written")
    # over an earlier export: that export stays as it was, loadable
    earlier = _copy(exported[1], tmp_path)
    before = {p.name: p.read_bytes() for p in earlier.iterdir()}
    with pytest.raises(ExportError):
        export_network(exported[0], earlier)
    assert {p.name: p.read_bytes() for p in earlier.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["copy"]
    _load(earlier)


def test_a_failed_export_through_the_command_exits_1_and_writes_nothing(
    tmp_path, monkeypatch, capsys
) -> None:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    from mrpp_agents import cli

    _failing_check(monkeypatch)
    out = tmp_path / "out"
    assert cli.main(["export", "--policy", "cnn-pretrained", "--out", str(out), "--atol", "0"]) == 1
    assert list(tmp_path.iterdir()) == []
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nothing was written" in err[0]


@pytest.mark.parametrize("atol", ["-1", "nan", "inf"])
def test_a_bad_atol_is_refused_up_front(tmp_path, capsys, atol) -> None:
    from mrpp_agents import cli
    from mrpp_agents.export import export_network

    out = tmp_path / "out"
    assert (
        cli.main(["export", "--policy", "cnn-pretrained", "--out", str(out), "--atol", atol]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--atol" in err[0] and f"got {float(atol)}" in err[0], err
    assert not out.exists()
    with pytest.raises(ValueError, match="atol must be a finite number >= 0"):
        export_network(_net("cnn"), out, atol=float(atol))
    assert not out.exists()


@pytest.mark.parametrize("kind", ["file", "folder"])
def test_out_that_is_not_an_export_folder_is_refused(tmp_path, capsys, kind) -> None:
    from mrpp_agents import cli

    out = tmp_path / "out"
    if kind == "file":
        out.write_text("x")
    else:
        out.mkdir()
        (out / "notes.txt").write_text("mine")
    assert cli.main(["export", "--policy", "cnn-pretrained", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mrpp: error: argument --out:"), err
    assert (out.read_text() == "x") if kind == "file" else sorted(os.listdir(out)) == ["notes.txt"]


_BAD_INPUTS = {
    "target out of range": ([[0, 1], [1, 5]], 2),
    "target -1": ([[0, 1], [1, -1]], 2),
    "source -1": ([[-1, 1], [1, 2]], 2),
    "source out of range": ([[7, 1], [1, 2]], 2),
    "extra edge_attr rows": ([[0, 1], [1, 2]], 3),
    "edge_index 1-D": ([0, 1], 2),
    "edge_index 3 rows": ([[0, 1], [1, 2], [2, 0]], 2),
    "float edge_index": ([[0.0, 1.0], [1.0, 2.0]], 2),
    "bad map size": ("small map", 2),
}


@pytest.mark.parametrize("case", list(_BAD_INPUTS))
def test_team_logits_refuses_what_policynet_refuses(exported, case) -> None:
    net, folder = exported
    runtime = _load(folder)
    edges, rows = _BAD_INPUTS[case]
    maps = np.zeros((3, 3, 8, 8) if edges == "small map" else (3, 3, 16, 16), np.float32)
    edge_index = np.array([[0, 1], [1, 2]] if edges == "small map" else edges)
    edge_attr = np.ones((rows, 2), np.float32)
    with pytest.raises(ValueError) as want, torch.no_grad():
        net(torch.from_numpy(maps), torch.from_numpy(edge_index), torch.from_numpy(edge_attr))
    with pytest.raises(ValueError) as got:
        runtime.team_logits(maps, edge_index, edge_attr)
    assert str(got.value) == str(want.value)
    with pytest.raises(ValueError) as robot_by_robot, torch.no_grad():
        net.decentralised_forward(*(torch.from_numpy(a) for a in (maps, edge_index, edge_attr)))
    assert str(robot_by_robot.value) == str(want.value)


def test_team_logits_of_no_robots_has_policynets_shape(exported) -> None:
    net, folder = exported
    maps, edge_index, edge_attr = (
        np.zeros((0, 3, 16, 16), np.float32),
        np.zeros((2, 0), np.int64),
        np.zeros((0, 2), np.float32),
    )
    with torch.no_grad():
        want = net(*(torch.from_numpy(a) for a in (maps, edge_index, edge_attr))).numpy()
    got = _load(folder).team_logits(maps, edge_index, edge_attr)
    assert got.shape == want.shape == (0, 9) and got.dtype == want.dtype
