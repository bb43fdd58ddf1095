"""The shuffled-neighbour control (:mod:`mrpp_agents.data.controls`): the remap, its
leak guards, folding of batches, and ``TrainConfig.neighbours`` in a behaviour-cloning
run (network-level tests: tests/mrpp_agents/nn/test_shuffled_neighbours.py)."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from checkpoint_support import tiny_dataset  # noqa: E402

from mrpp_agents import load_policy  # noqa: E402
from mrpp_agents.bc.config import TrainConfig  # noqa: E402
from mrpp_agents.bc.steps import neighbour_batches, split_metrics  # noqa: E402
from mrpp_agents.bc.train import train  # noqa: E402
from mrpp_agents.data.batching import TeamSample, collate_teams, concat_batches  # noqa: E402
from mrpp_agents.data.controls import (  # noqa: E402
    check_shufflable,
    leak_free_cycle,
    shuffled_batch,
    shuffled_batches,
    shuffled_senders,
)
from mrpp_agents.data.loading import TeamSnapshotDataset, make_loader  # noqa: E402
from mrpp_agents.runs.checkpoint import load_network  # noqa: E402

# -- synthetic teams ----------------------------------------------------------------------


def sample(k: int, world: int, index: int, rng: np.random.Generator) -> TeamSample:
    """A team of ``k`` robots with random tensors and a random in-team graph."""
    pairs = [(j, i) for j in range(k) for i in range(k) if i != j and rng.random() < 0.7]
    edge_index = torch.tensor(pairs, dtype=torch.int64).reshape(-1, 2).T.contiguous()
    e = edge_index.shape[1]
    return TeamSample(
        robot_ids=torch.arange(k),
        local_map=torch.from_numpy(rng.random((k, 3, 4, 4)).astype(np.float32)),
        lidar=torch.rand(k, 3),
        goal=torch.rand(k, 2),
        neighbor_mask=torch.rand(k, 6),
        neighbor_offset=torch.rand(k, 6, 2),
        labels=torch.from_numpy(rng.integers(0, 9, k)),
        distance=torch.rand(k),
        costs=torch.rand(k, 9),
        edge_index=edge_index,
        edge_attr=torch.rand(e, 2),
        world=world,
        step=index % 3,
        index=index,
    )


def teams(sizes, worlds=None, seed: int = 0) -> list[TeamSample]:
    rng = np.random.default_rng(seed)
    worlds = range(len(sizes)) if worlds is None else worlds
    return [sample(k, w, i, rng) for i, (k, w) in enumerate(zip(sizes, worlds, strict=True))]


def rank(batch_ptr: torch.Tensor, team: torch.Tensor, nodes: torch.Tensor) -> torch.Tensor:
    return nodes - batch_ptr[team[nodes]]


# -- the remap ----------------------------------------------------------------------------


@pytest.mark.parametrize("hops", [1, 2, 3])
def test_remap_keeps_receivers_and_geometry_and_maps_into_the_next_team(hops):
    """Uneven teams (1 to 6 robots): every edge keeps its receiver and its (r, theta);
    its sender becomes the robot of team (t + 1) mod B with in-team index r mod n."""
    sizes = [4, 6, 1, 3, 5, 2][: max(hops + 1, 4)]
    batch = collate_teams(teams(sizes, seed=hops))
    shuffled = shuffled_batch(batch, hops)
    src, dst = batch.edge_index
    new_src, new_dst = shuffled.edge_index
    assert shuffled.edge_index.shape == batch.edge_index.shape
    assert torch.equal(new_dst, dst)
    assert shuffled.edge_attr is batch.edge_attr
    b, team, ptr = batch.num_teams, batch.batch, batch.ptr
    sizes_t = ptr[1:] - ptr[:-1]
    assert torch.equal(team[new_src], (team[src] + 1) % b)
    assert torch.equal(rank(ptr, team, new_src), rank(ptr, team, src) % sizes_t[team[new_src]])
    # the same without worlds (each team its own world: the identity cycle)
    assert torch.equal(shuffled_senders(batch.edge_index, team, hops), shuffled.edge_index)


def test_remap_takes_the_teams_as_given_not_as_sorted():
    """Team ids need not be sorted, contiguous or start at 0 (ranks are node order)."""
    team = torch.tensor([7, 3, 7, 3, 3, 9])
    ei = torch.tensor([[0, 2, 1, 3, 4, 5], [2, 0, 3, 4, 1, 5]])
    out = shuffled_senders(ei, team, 2)
    # teams in id order 3 -> 7 -> 9 -> 3: 7's robots (0, 2) send as 9's (5, 5);
    # 3's robots (1, 3, 4) as 7's (0, 2, 0); 9's robot 5 as 3's first (1)
    assert out.tolist() == [[5, 5, 0, 2, 0, 1], ei[1].tolist()]


@pytest.mark.parametrize("hops", [1, 2, 3])
def test_too_few_teams_for_the_hops_is_an_error(hops):
    """With B <= hops a team's own robots would reach it back; B = hops + 1 is fine."""
    for b in range(1, hops + 1):
        batch = collate_teams(teams([3] * b))
        with pytest.raises(ValueError, match=rf"{b} team\(s\).*hops={hops}"):
            shuffled_senders(batch.edge_index, batch.batch, hops)
    batch = collate_teams(teams([3] * (hops + 1)))
    shuffled_senders(batch.edge_index, batch.batch, hops)


def test_bad_inputs_are_errors():
    batch = collate_teams(teams([3, 3]))
    with pytest.raises(ValueError, match="hops must be an integer >= 1"):
        shuffled_senders(batch.edge_index, batch.batch, 0)
    cross = torch.tensor([[0], [4]])  # team 0 -> team 1
    with pytest.raises(ValueError, match="joins two teams"):
        shuffled_senders(cross, batch.batch, 1)
    with pytest.raises(ValueError, match="outside"):
        shuffled_senders(torch.tensor([[0], [6]]), batch.batch, 1)


def _leak_free(order, worlds, hops):
    b = len(order)
    return all(
        worlds[order[k]] != worlds[order[(k + d) % b]] for k in range(b) for d in range(1, hops + 1)
    )


def test_leak_free_cycle_against_brute_force():
    """Every order it returns is a permutation whose ``hops`` successors of each team are
    of other worlds; it is the identity when that qualifies; and on every small case it
    finds one exactly when a brute-force search over all orders does (B <= 6), which is
    exactly when every world has ``c`` teams with ``c * (hops + 1) <= B``."""
    rng = np.random.default_rng(3)
    for _ in range(150):
        b = int(rng.integers(2, 7))
        hops = int(rng.integers(1, 4))
        worlds = rng.integers(0, int(rng.integers(1, b + 1)), b).tolist()
        order = leak_free_cycle(worlds, hops)
        exists = any(_leak_free(list(p), worlds, hops) for p in itertools.permutations(range(b)))
        assert (order is not None) == exists, (worlds, hops)
        assert exists == (max(worlds.count(w) for w in worlds) * (hops + 1) <= b)
        if order is not None:
            assert sorted(order) == list(range(b)) and _leak_free(order, worlds, hops)
            if _leak_free(list(range(b)), worlds, hops):
                assert order == list(range(b))


def test_snapshots_of_one_world_never_exchange_messages():
    """Four snapshots per world, consecutive (as a split stores them): with worlds the
    cycle interleaves them, so no receiver hears a snapshot of its own world within
    ``hops`` layers; a batch of too few worlds is refused."""
    worlds = [w for w in range(4) for _ in range(4)]  # 0 0 0 0 1 1 1 1 ...
    batch = collate_teams(teams([3] * 16, worlds))
    for hops in (1, 2, 3):
        out = shuffled_batch(batch, hops).edge_index
        donor = batch.batch[out[0]]
        receiver = batch.batch[out[1]]
        assert (batch.worlds[donor] != batch.worlds[receiver]).all()
    with pytest.raises(ValueError, match="no leak-free cycle of 16 teams from 4 world"):
        shuffled_batch(batch, 4)
    # without worlds the identity cycle would pair snapshots of one world
    plain = shuffled_senders(batch.edge_index, batch.batch, 1)
    assert (batch.worlds[batch.batch[plain[0]]] == batch.worlds[batch.batch[plain[1]]]).any()


# -- batches ------------------------------------------------------------------------------


def _assert_same_batch(a, b):
    for name, value in vars(a).items():
        other = getattr(b, name)
        if isinstance(value, torch.Tensor):
            assert torch.equal(value, other), name
        else:
            assert value == other, name


def test_concat_batches_equals_one_collation():
    samples = teams([2, 5, 1, 4, 3, 3])
    parts = [collate_teams(samples[:2]), collate_teams(samples[2:3]), collate_teams(samples[3:])]
    _assert_same_batch(concat_batches(parts), collate_teams(samples))


def test_short_and_unshufflable_batches_are_folded_into_a_neighbour():
    """hops = 2: a first batch with a world twice among 3 teams absorbs the next one
    (6 teams: enough); a last batch of 1 team joins the previous one; every team comes
    out once, in order, remapped leak-free."""
    samples = teams([3] * 10, worlds=[0, 0, 1, 2, 3, 4, 5, 6, 7, 8])
    stream = [collate_teams(samples[s]) for s in (slice(0, 3), slice(3, 6), slice(6, 9))]
    stream.append(collate_teams(samples[9:]))
    out = list(shuffled_batches(stream, 2))
    assert [b.num_teams for b in out] == [6, 4]
    assert torch.cat([b.indices for b in out]).tolist() == list(range(10))
    for b in out:
        src, dst = b.edge_index
        assert (b.worlds[b.batch[src]] != b.worlds[b.batch[dst]]).all()
    with pytest.raises(ValueError, match="no leak-free cycle"):
        list(shuffled_batches([collate_teams(teams([3] * 4, worlds=[5] * 4))], 1))


def test_own_neighbours_are_the_batches_themselves():
    stream = [collate_teams(teams([3, 3]))]
    assert neighbour_batches(stream, "own", 2) is stream
    with pytest.raises(ValueError, match="neighbours"):
        neighbour_batches(stream, "others", 2)


def test_neighbours_setting_is_validated():
    assert TrainConfig().neighbours == "own"
    with pytest.raises(ValueError, match=r"TrainConfig\.neighbours .*'everyone'"):
        TrainConfig(neighbours="everyone")


# -- a behaviour-cloning run ---------------------------------------------------------------

TINY = TrainConfig(epochs=2, iterations=3, batch_size=4, seed=0, neighbours="shuffled")


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return tiny_dataset(tmp_path_factory.mktemp("data"))


def test_bad_control_settings_fail_before_the_run_starts(data, tmp_path):
    with pytest.raises(ValueError, match="model 'cnn' has no neighbours"):
        train("cnn", data, tmp_path / "cnn", config=TINY, progress=False)
    with pytest.raises(ValueError, match=r"batch_size=2 is below hops \+ 1 = 3"):
        train("geognn", data, tmp_path / "b", hops=2, config={**vars(TINY), "batch_size": 2})
    with pytest.raises(ValueError, match="the val split has 2"):
        train("geognn", data, tmp_path / "w", hops=2, config=TINY, progress=False)
    for name in ("cnn", "b", "w"):
        assert not (tmp_path / name / "config.json").exists()
    check_shufflable(TeamSnapshotDataset(data, "val"), 1)


def test_a_shuffled_run_reports_the_controls_metrics_and_is_no_policy(data, tmp_path):
    """hops = 1: the run trains (training batches folded where a world repeats), its
    test metrics are those of the best network under the control, and neither
    ``load_policy`` nor a fine-tuning init accepts it."""
    run = tmp_path / "run"
    result = train("geognn", data, run, hops=1, config=TINY, progress=False)
    assert json.loads((run / "config.json").read_text())["training"]["neighbours"] == "shuffled"
    net = load_network(run)
    loader = make_loader(data, "test", batch_size=64, shuffle=False)
    control = split_metrics(net, loader, "cpu", "shuffled")
    own = split_metrics(net, loader, "cpu", "own")
    assert result["test_loss"] == pytest.approx(control["loss"], rel=1e-6)
    assert result["test_accuracy"] == control["accuracy"]
    assert own["loss"] != pytest.approx(control["loss"], rel=1e-6)
    with pytest.raises(ValueError, match="open-loop control only"):
        load_policy(run)
    from mrpp_agents.rl.finetune import resolve_init

    with pytest.raises(ValueError, match="open-loop control only"):
        resolve_init(run)


def test_network_predictions_under_the_control_are_the_shuffled_batches_logits(tmp_path):
    from mrpp_agents.evaluation.offline import network_predictions
    from mrpp_agents.nn import PolicyNet

    data = tiny_dataset(tmp_path)
    torch.manual_seed(0)
    net = PolicyNet("geognn", hops=1).eval()
    own = network_predictions(net, data, "test")
    shuffled = network_predictions(net, data, "test", neighbours="shuffled")
    np.testing.assert_array_equal(shuffled.labels, own.labels)  # the same robots, in order
    np.testing.assert_array_equal(shuffled.worlds, own.worlds)
    loader = list(make_loader(data, "test", batch_size=64, shuffle=False))
    with torch.no_grad():
        logits = [net(b.local_map, b.edge_index, b.edge_attr) for b in shuffled_batches(loader, 1)]
        plain = [net(b.local_map, b.edge_index, b.edge_attr) for b in loader]
    np.testing.assert_array_equal(shuffled.actions, torch.cat(logits).argmax(1).numpy())
    assert not torch.allclose(torch.cat(logits), torch.cat(plain))  # other senders, other logits
    with pytest.raises(ValueError, match="neighbours"):
        network_predictions(net, data, "test", neighbours="random")
    with pytest.raises(ValueError, match="GNN"):
        network_predictions(PolicyNet("cnn"), data, "test", neighbours="shuffled")
