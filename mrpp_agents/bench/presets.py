"""Presets of the benchmark harness: how much of the paper's protocol to run.

=========  ==================================================================================
preset     what it runs
=========  ==================================================================================
``smoke``  a plumbing check in about a minute (CI, the README's first command): one data
           set of 40 snapshots with 5-robot teams, cnn + geognn at 1 hop, 2 optimizer
           steps, 2 evaluation maps, short speed runs. Its numbers are near chance and
           are not results; the report says so.
``quick``  a meaningful subset in about an hour on a 2-core CPU: the 4 data sets (1000
           snapshots each), all 5 models at 2 hops, 3 × 50 iterations, Table II on 50
           maps per map type, the Table III ablation on ``simple-random``, a small
           DAgger stage (2 rounds × 4 episodes × 50 steps) from every Table II model
``cpu``    the frozen-encoder protocol (:mod:`mrpp_agents.bench.records.frozen`), built
           to settle "does communication help?" on a 2-core CPU: all 6 data sets (the
           paper's 4 and the ``walls`` family, 2500 snapshots each); per data set one
           CNN trained end to end (8 × 100 steps), its encoder's features cached, and
           the head of every model (CNN mapper; GraphSAGE, MAGAT, g-GNN, GeoGNN with
           legendre, fourier and ``edge_basis="none"``, at 2 hops) trained on them for
           1500 steps at 3 seeds; paired differences against the CNN head; Table II for
           CNN and GeoGNN (and GeoGNN without edges) on 200 maps per column (simple,
           complex, walls). Two choices keep it within its budget: the stage-1 CNN
           trains under bfloat16 autocast (``TrainConfig.amp``: 2.7× faster on this
           CPU class, −0.6 points at the same seed, and every head sees the same
           features, so the paired comparisons are unaffected; the cache itself is
           computed in float32), and there is no DAgger stage (measured on its own: the
           ``dagger-gain`` preset below, ``results/dagger/``)
``cpu-comm``  ``cpu`` without its bias against communication: stage 1 trains GeoGNN
           (2 hops) end to end, with communication in the loop, and every head is
           trained on *its* frozen encoder (``Preset.stage1_model``); everything else
           as ``cpu``. Not run yet at its full size (hours on 2 cores)
``paper``  the full protocol (a GPU or a cluster): 10 000 snapshots per data set, hops 1–3,
           best of 5 seeds, 100 × 1000 iterations, 500 maps per map type
=========  ==================================================================================

Two experiment presets (:mod:`mrpp_agents.bench.experiments`; their scripts
``benchmarks/finetune_gain.py`` and ``benchmarks/dagger_gain.py`` build the same presets
from their flags):

=================  ========================================================================
preset             what it runs
=================  ========================================================================
``finetune-gain``  PPO fine-tuning of ``geognn-pretrained`` (the ``FinetuneConfig``
                   defaults: 12,288 team steps) at seeds 0, 1, 2; BC and each run's
                   ``best.pt`` on the same 200 complex test worlds of seed 0; fine-tuned
                   − BC paired per seed and over the seeds (``finetune_gain.json``)
``dagger-gain``    ``results/dagger/``'s reduced budget: ``complex-random`` (2000
                   snapshots), CNN and GeoGNN BC (hops 2, 4 × 60 steps), DAgger from
                   each (3 rounds × 8 episodes × 80 steps, 10 validation worlds), expert,
                   BC and DAgger (best and last round) on 200 test worlds with and
                   without the safety layer; DAgger − BC paired and the SR gap to the
                   expert closed (``dagger_gain.json``, ``dagger_gain.md``)
=================  ========================================================================

Selection is on validation only everywhere: a training run keeps its best-validation
checkpoint, Table II evaluates the seed with the best validation accuracy, and a run's
test split is read once (for its kept checkpoint).

Table II evaluates the models trained on ``{map_type}-random`` at ``table2_hops`` (the
best seed by validation accuracy), inside the paper's safe sequential execution, next to
the expert. Table III trains GeoGNN at ``ablation_hops`` with each ``edge_basis`` (and our
``angular_basis="fourier"``) on ``ablation_dataset``, and evaluates each variant (best
seed) the same way on ``eval_maps`` maps of that data set's map type (its FT/SR columns).

A preset holds the :class:`~mrpp_env.EnvConfig` of its data sets and evaluation maps
(``env``) and the :class:`~mrpp_agents.bc.config.TrainConfig` of its training runs
(``train``; each cell replaces its ``seed``), so no field of either is repeated here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from mrpp_agents.bc.config import TrainConfig
from mrpp_agents.bench.experiments import DaggerGain, FinetuneGain
from mrpp_agents.bench.protocol import (  # noqa: F401 (re-exported)
    ABLATION_VARIANTS,
    EVAL_WORLDS,
    MAP_TYPES,
    PAPER_MAP_TYPES,
    PAPER_MAPS,
    PAPER_STEPS,
    PAPER_TABLES,
    TABLES,
)
from mrpp_agents.bench.speed import BENCHMARKS
from mrpp_agents.dagger.config import DaggerConfig
from mrpp_agents.frozen.heads import HeadConfig
from mrpp_agents.nn import NETWORKS
from mrpp_agents.policies.rules import RULES
from mrpp_env._util.validation import (
    check_bool,
    check_choice,
    check_int,
    check_int_tuple,
    fail,
)
from mrpp_env.config import EnvConfig
from mrpp_env.datasets import DATASETS, PAPER_DATASETS

_OWNER = "Preset"


@dataclass(frozen=True)
class Preset:
    """Everything a harness run does (see the module table).

    Attributes:
        name: the preset's name (``--preset``).
        datasets: Table I data sets; ``snapshots`` team snapshots each.
        models, hops, seeds: Table I's networks, interaction layers and seeds (CNN is
            trained once, at ``hops[0]``).
        eval_maps, eval_map_types: closed-loop maps per map type, and the map types.
        table2_hops: the hops of the Table II models.
        ablation_dataset, ablation_hops, ablation_variants: Table III.
        env: the env of the data sets and evaluation maps (map type and placement set
            per data set / map type).
        train: the behaviour-cloning run configuration (its ``seed`` is replaced by each
            cell's seed).
        speed_args: ``(benchmark name, extra command-line arguments)`` pairs of the speed
            cells (benchmarks not listed run with their defaults).
        rules: rule baselines (:mod:`mrpp_agents.policies.rules`) in Tables I and II.
        ceiling_labels: test robots relabelled per data set for its information ceiling
            (:mod:`mrpp_env.datasets.ceiling`; 0 skips it).
        edge_drop: also evaluate every Table II GNN in closed loop with its edges dropped.
        head: ``None`` for the end-to-end protocol (every Table I cell trains its whole
            network); a :class:`~mrpp_agents.frozen.HeadConfig` for the frozen-encoder
            protocol (:mod:`mrpp_agents.bench.records.frozen`): one CNN per data set is
            trained end to end with ``train``, its encoder's features cached, and every
            Table I cell trains only its model's head on them with this config.
        stage1_model: frozen-encoder protocol only: the network whose encoder stage 1
            trains end to end and freezes (``"cnn"``, each robot's own label, the
            default; ``"geognn"`` at ``table2_hops``, communication in the loop, as in
            ``cpu-comm``).
        head_variants: frozen-encoder protocol only: GeoGNN variants
            (:data:`ABLATION_VARIANTS`) also trained as Table I heads on every data set.
        table2_models: the models evaluated in closed loop (Table II); ``None`` = all of
            ``models``.
        dagger: ``None`` (no DAgger stage) or the :class:`~mrpp_agents.dagger.DaggerConfig`
            of the DAgger stage (:mod:`mrpp_agents.bench.records.dagger`): every
            closed-loop model is also trained by DAgger from its Table II run and
            evaluated beside it.
        plumbing_check: the budget is too small for the numbers to mean anything; the
            report says so at the top.
        tables: what the preset runs (:data:`~mrpp_agents.bench.protocol.TABLES`;
            ``only`` / ``--only`` picks among them). The fields of a table the preset
            does not run may stay empty (the fine-tuning experiment has no data sets).
        eval_seed: the evaluation seed of the closed-loop cells (Tables II / III; 0 as in
            ``mrpp evaluate``) and of their paired bootstraps.
        finetune: the fine-tuning experiment (:class:`~mrpp_agents.bench.experiments.
            FinetuneGain`), with the ``finetune`` table; else ``None``.
        dagger_gain: the DAgger-gain comparison (:class:`~mrpp_agents.bench.experiments.
            DaggerGain`, needs ``dagger``); else ``None``.
    """

    name: str
    datasets: tuple[str, ...] = ()
    snapshots: int = 0
    models: tuple[str, ...] = ()
    hops: tuple[int, ...] = (2,)
    seeds: tuple[int, ...] = (0,)
    eval_maps: int = 0
    eval_map_types: tuple[str, ...] = ()
    table2_hops: int = 2
    ablation_dataset: str = ""
    ablation_hops: int = 2
    ablation_variants: tuple[str, ...] = ()
    env: EnvConfig = field(default_factory=EnvConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    speed_args: tuple[tuple[str, tuple[str, ...]], ...] = ()
    plumbing_check: bool = False
    rules: tuple[str, ...] = ("greedy", "greedy-safe")
    ceiling_labels: int = 1000
    edge_drop: bool = True
    head: HeadConfig | None = None
    stage1_model: str = "cnn"
    head_variants: tuple[str, ...] = ()
    table2_models: tuple[str, ...] | None = None
    dagger: DaggerConfig | None = None
    tables: tuple[str, ...] = PAPER_TABLES
    eval_seed: int = 0
    finetune: FinetuneGain | None = None
    dagger_gain: DaggerGain | None = None

    def __post_init__(self) -> None:
        if isinstance(self.tables, str) or not self.tables:
            fail(_OWNER, "tables", f"a non-empty tuple of {TABLES}", self.tables)
        for t in self.tables:
            check_choice(_OWNER, "tables", t, TABLES)
        object.__setattr__(self, "tables", tuple(self.tables))
        paper = bool(set(self.tables) & {"table1", "table2", "table3"})
        for name, choices, needed in (
            ("datasets", DATASETS, paper),
            ("models", NETWORKS, paper),
            ("eval_map_types", MAP_TYPES, "table2" in self.tables),
            ("ablation_variants", ABLATION_VARIANTS, "table3" in self.tables),
        ):
            values = getattr(self, name)
            if isinstance(values, str) or (needed and not values):
                fail(_OWNER, name, f"a non-empty tuple of {sorted(choices)}", values)
            for v in values:
                check_choice(_OWNER, name, v, sorted(choices))
            object.__setattr__(self, name, tuple(values))
        if "table3" in self.tables:
            check_choice(_OWNER, "ablation_dataset", self.ablation_dataset, self.datasets)
        check_choice(_OWNER, "stage1_model", self.stage1_model, NETWORKS)
        for name, needed in (("snapshots", paper), ("eval_maps", paper)):
            check_int(_OWNER, name, getattr(self, name), 1 if needed else 0)
        check_int(_OWNER, "eval_seed", self.eval_seed, 0)
        self._check_experiments()
        for name in ("table2_hops", "ablation_hops"):
            check_int(_OWNER, name, getattr(self, name), 1, 3)
        object.__setattr__(self, "hops", check_int_tuple(_OWNER, "hops", self.hops, 1))
        object.__setattr__(self, "seeds", check_int_tuple(_OWNER, "seeds", self.seeds, 0))
        if not isinstance(self.env, EnvConfig):
            fail(_OWNER, "env", "an EnvConfig", self.env)
        if not isinstance(self.train, TrainConfig):
            fail(_OWNER, "train", "a TrainConfig", self.train)
        check_bool(_OWNER, "plumbing_check", self.plumbing_check)
        check_bool(_OWNER, "edge_drop", self.edge_drop)
        if self.head is not None and not isinstance(self.head, HeadConfig):
            fail(_OWNER, "head", "None or a HeadConfig", self.head)
        if isinstance(self.head_variants, str):
            fail(
                _OWNER,
                "head_variants",
                f"a tuple of {sorted(ABLATION_VARIANTS)}",
                self.head_variants,
            )
        for v in self.head_variants:
            check_choice(_OWNER, "head_variants", v, sorted(ABLATION_VARIANTS))
        if self.head_variants and self.head is None:
            fail(_OWNER, "head_variants", "() unless head is set", self.head_variants)
        object.__setattr__(self, "head_variants", tuple(self.head_variants))
        if self.dagger is not None and not isinstance(self.dagger, DaggerConfig):
            fail(_OWNER, "dagger", "None or a DaggerConfig", self.dagger)
        if self.table2_models is not None:
            if isinstance(self.table2_models, str):
                fail(
                    _OWNER, "table2_models", f"None or a tuple of {self.models}", self.table2_models
                )
            for m in self.table2_models:
                check_choice(_OWNER, "table2_models", m, self.models)
            object.__setattr__(self, "table2_models", tuple(self.table2_models))
        check_int(_OWNER, "ceiling_labels", self.ceiling_labels, 0)
        if isinstance(self.rules, str):
            fail(_OWNER, "rules", f"a tuple of {RULES}", self.rules)
        for rule in self.rules:
            check_choice(_OWNER, "rules", rule, RULES)
        object.__setattr__(self, "rules", tuple(self.rules))
        pairs = []
        for pair in self.speed_args:
            ok = isinstance(pair, tuple) and len(pair) == 2 and not isinstance(pair[1], str)
            if not ok or not all(isinstance(a, str) for a in pair[1]):
                fail(_OWNER, "speed_args", "(name, tuple of str) pairs", pair)
            check_choice(_OWNER, "speed_args", pair[0], tuple(BENCHMARKS))
            pairs.append((pair[0], tuple(pair[1])))
        object.__setattr__(self, "speed_args", tuple(pairs))

    def _check_experiments(self) -> None:
        if self.finetune is not None and not isinstance(self.finetune, FinetuneGain):
            fail(_OWNER, "finetune", "None or a FinetuneGain", self.finetune)
        if (self.finetune is not None) != ("finetune" in self.tables):
            fail(_OWNER, "finetune", "set exactly when tables include 'finetune'", self.finetune)
        if self.dagger_gain is not None:
            if not isinstance(self.dagger_gain, DaggerGain):
                fail(_OWNER, "dagger_gain", "None or a DaggerGain", self.dagger_gain)
            if self.dagger is None or "table2" not in self.tables:
                fail(_OWNER, "dagger_gain", "None unless dagger is set and table2 runs",
                     self.dagger_gain)  # fmt: skip

    @property
    def safety_off_maps(self) -> int:
        """Closed-loop maps without the safety layer (the DAgger-gain comparison)."""
        gain = self.dagger_gain
        return self.eval_maps if gain is None or gain.safety_off_maps is None else (
            gain.safety_off_maps)  # fmt: skip

    def speed_args_of(self, benchmark: str) -> tuple[str, ...]:
        """The extra command-line arguments of speed benchmark ``benchmark``."""
        return next((args for name, args in self.speed_args if name == benchmark), ())

    @property
    def closed_loop_models(self) -> tuple[str, ...]:
        """The models of Table II (:attr:`table2_models`, or every model)."""
        return self.models if self.table2_models is None else self.table2_models

    @property
    def optimizer_steps(self) -> int:
        """Optimizer steps of one training run (epochs × iterations)."""
        return self.train.epochs * self.train.iterations

    # ------------------------------------------------------------------ JSON

    def to_json(self) -> dict[str, Any]:
        """JSON-ready dict (``env`` and ``train`` nested, ``speed_args`` as an object)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            out[f.name] = list(value) if isinstance(value, tuple) else value
        out["env"] = self.env.to_dict()
        out["train"] = dataclasses.asdict(self.train)
        out["speed_args"] = {name: list(args) for name, args in self.speed_args}
        out["head"] = None if self.head is None else dataclasses.asdict(self.head)
        out["dagger"] = None if self.dagger is None else self.dagger.to_json()
        # the fields added with the experiments are written only when set, so a paper
        # preset's JSON (and the preset_sha256 of its records) stays what it was
        for name, default in _OPTIONAL.items():
            if out[name] == default:
                del out[name]
            else:
                value = getattr(self, name)
                out[name] = value.to_json() if hasattr(value, "to_json") else out[name]
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Preset:
        """Inverse of :meth:`to_json`; also reads the flat format of results written
        before presets held configs (``n_robots``, ``n_obstacles``, ``epochs``,
        ``iterations``, ``batch_size`` as top-level keys)."""
        d = dict(data)
        env = d.pop("env", None)
        legacy_env = {k: d.pop(k) for k in ("n_robots", "n_obstacles") if k in d}
        env_config = EnvConfig.from_dict(env) if env is not None else EnvConfig(**legacy_env)
        train = d.pop("train", None)
        legacy_train = {k: d.pop(k) for k in ("epochs", "iterations", "batch_size") if k in d}
        train_config = TrainConfig(**(train if train is not None else legacy_train))
        speed = d.pop("speed_args", {}) or {}
        known = PRESETS.get(d.get("name"))
        # a stage written before it existed takes the named preset's current setting,
        # so an old folder of a built-in preset resumes with the preset's new cells
        head_config = known.head if known and "head" not in d else None
        if d.get("head") is not None:
            head_config = HeadConfig.from_json(d["head"])
        dagger_config = known.dagger if known and "dagger" not in d else None
        if d.get("dagger") is not None:
            dagger_config = DaggerConfig.from_json(d["dagger"])
        d.pop("head", None)
        d.pop("dagger", None)
        finetune = d.pop("finetune", None)
        dagger_gain = d.pop("dagger_gain", None)
        if "plumbing_check" not in d:
            d["plumbing_check"] = known.plumbing_check if known else False
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"Preset JSON has unknown field(s) {unknown}")
        for k, v in d.items():
            if isinstance(v, list):
                d[k] = tuple(v)
        speed_args = tuple((str(n), tuple(a)) for n, a in speed.items())
        return cls(
            **d,
            env=env_config,
            train=train_config,
            speed_args=speed_args,
            head=head_config,
            dagger=dagger_config,
            finetune=None if finetune is None else FinetuneGain.from_json(finetune),
            dagger_gain=None if dagger_gain is None else DaggerGain.from_json(dagger_gain),
        )


_OPTIONAL: dict[str, Any] = {
    "stage1_model": "cnn",
    "tables": list(PAPER_TABLES),
    "eval_seed": 0,
    "finetune": None,
    "dagger_gain": None,
}
"""The fields :meth:`Preset.to_json` leaves out at these values."""


_CPU = Preset(
    name="cpu",
    datasets=tuple(sorted(DATASETS)),
    snapshots=2500,
    models=NETWORKS,
    hops=(2,),
    seeds=(0, 1, 2),
    eval_maps=200,
    eval_map_types=MAP_TYPES,
    table2_hops=2,
    ablation_dataset="simple-random",
    ablation_hops=2,
    ablation_variants=("none",),
    env=EnvConfig(n_robots=15, n_obstacles=30),
    train=TrainConfig(epochs=8, iterations=100, batch_size=16, amp=True),
    head=HeadConfig(steps=1500, batch_size=16, eval_every=250),
    head_variants=("fourier", "none"),
    table2_models=("cnn", "geognn"),
    speed_args=(("env", ("--steps", "1000")),),
)
"""The ``cpu`` preset (module table); ``cpu-comm`` is it with a GeoGNN stage 1."""


PRESETS: dict[str, Preset] = {
    "smoke": Preset(
        name="smoke",
        datasets=("simple-random",),
        snapshots=40,
        models=("cnn", "geognn"),
        hops=(1,),
        seeds=(0,),
        eval_maps=2,
        eval_map_types=("simple",),
        table2_hops=1,
        ablation_dataset="simple-random",
        ablation_hops=1,
        ablation_variants=("none", "fourier"),
        env=EnvConfig(n_robots=5, n_obstacles=10),
        train=TrainConfig(epochs=1, iterations=2, batch_size=4),
        ceiling_labels=30,
        speed_args=(
            (
                "env",
                ("--steps", "100", "--skip-vmas", "--lidar-calls", "100", "--expert-worlds", "2"),
            ),
            ("data", ("--snapshots", "100")),
            ("policy", ("--steps", "1")),
        ),
        plumbing_check=True,
    ),
    "quick": Preset(
        name="quick",
        datasets=tuple(sorted(PAPER_DATASETS)),
        snapshots=1000,
        models=NETWORKS,
        hops=(2,),
        seeds=(0,),
        eval_maps=50,
        eval_map_types=PAPER_MAP_TYPES,
        table2_hops=2,
        ablation_dataset="simple-random",
        ablation_hops=2,
        ablation_variants=tuple(ABLATION_VARIANTS),
        env=EnvConfig(n_robots=15, n_obstacles=30),
        train=TrainConfig(epochs=3, iterations=50, batch_size=16),
        dagger=DaggerConfig(rounds=2, episodes_per_round=4, steps_per_round=50, val_maps=5),
        speed_args=(("env", ("--steps", "1000")),),
    ),
    "cpu": _CPU,
    "cpu-comm": dataclasses.replace(_CPU, name="cpu-comm", stage1_model="geognn"),
    "paper": Preset(
        name="paper",
        datasets=tuple(sorted(PAPER_DATASETS)),
        snapshots=10_000,
        models=NETWORKS,
        hops=(1, 2, 3),
        seeds=(0, 1, 2, 3, 4),
        eval_maps=PAPER_MAPS,
        eval_map_types=PAPER_MAP_TYPES,
        table2_hops=2,
        ablation_dataset="simple-random",
        ablation_hops=2,
        ablation_variants=tuple(ABLATION_VARIANTS),
        env=EnvConfig(n_robots=15, n_obstacles=30),
        train=TrainConfig(epochs=100, iterations=1000, batch_size=16),
        dagger=DaggerConfig(),
    ),
    "finetune-gain": Preset(
        name="finetune-gain",
        tables=("finetune",),
        finetune=FinetuneGain(init="geognn-pretrained", seeds=(0, 1, 2), test_maps=200),
    ),
    "dagger-gain": Preset(
        name="dagger-gain",
        datasets=("complex-random",),
        snapshots=2000,
        models=("cnn", "geognn"),
        hops=(2,),
        seeds=(0,),
        eval_maps=200,
        eval_map_types=("complex",),
        table2_hops=2,
        train=TrainConfig(epochs=4, iterations=60),
        rules=(),
        ceiling_labels=0,
        edge_drop=False,
        dagger=DaggerConfig(rounds=3, episodes_per_round=8, steps_per_round=80, val_maps=10),
        tables=("table1", "table2"),
        dagger_gain=DaggerGain(last="always"),
    ),
}
"""The presets by name."""
