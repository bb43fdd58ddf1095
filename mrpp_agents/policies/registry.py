"""``make_policy`` / ``load_policy`` / ``resolve_policy``: every policy behind one name.

=============  ===============================================================
name           policy
=============  ===============================================================
``expert``     :class:`~mrpp_agents.policies.protocol.ExpertPolicy` (the env's labels)
``greedy``     :class:`~mrpp_agents.policies.rules.GreedyPolicy`: the move nearest the goal bearing
``greedy-safe``  the same, skipping moves its own lidar shows to be blocked
``cnn``        Mini-VGG encoder + action mapper, no communication
``graphsage``  + GraphSAGE interaction layers
``magat``      + MAGAT key-query attention layers (Li et al. 2021)
``ggnn``       + g-GNN FiLM edge-conditioned layers (Zhou et al. 2022)
``geognn``     + GeoGNN DimeConv layers (the paper); options ``edge_basis`` and
               ``angular_basis`` (see :class:`mrpp_agents.nn.GeoGNNLayer`)
=============  ===============================================================

Learned policies are :class:`~mrpp_agents.policies.protocol.TorchPolicy` objects around a
:class:`~mrpp_agents.nn.PolicyNet` (fresh weights from ``make_policy``, trained ones
from ``load_policy``). Wrap any of them in
:class:`~mrpp_agents.policies.safety.SafeSequentialPolicy` for the paper's safe execution.

One resolution of "which policy" for every entry point
    :func:`resolve_policy` turns what a user names (``mrpp evaluate --policy ...``, the
    Python ``evaluate(policy)``) into a :class:`~mrpp_agents.policies.protocol.Policy`, trying in
    this order:

    1. a :class:`Policy` object: itself; any other callable: a team function
       ``fn(observations, infos) -> {agent: action or (9,) scores}``
       (:class:`~mrpp_agents.policies.protocol.TeamFunctionPolicy`);
    2. a name of :data:`NAMED_POLICIES` (``"expert"``; rule policies are added there);
    3. a shipped pretrained name (:data:`mrpp_agents.policies.pretrained.PRETRAINED`) or a run
       directory: its trained network (:func:`resolve_run_dir`, :func:`load_policy`);
    4. ``path/to/file.py:ATTR`` or ``package.module:ATTR``: the object ``ATTR`` (dots
       allowed, ``module:Class.factory``) of that file or module, turned into a policy
       by :func:`policy_from_object`. **This imports and runs the file** (or module),
       with this process's rights, once per process (each evaluation worker imports it
       again): name only files you trust.

    Anything else is a ``ValueError`` that lists these forms. :func:`resolve_run_dir`
    is the "pretrained name or run directory" part alone (what fine-tuning starts from).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import os
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from mrpp_agents.nn import NETWORKS, PolicyNet
from mrpp_agents.policies.pretrained import PRETRAINED, pretrained_path
from mrpp_agents.policies.protocol import ExpertPolicy, Policy, TeamFunctionPolicy, TorchPolicy
from mrpp_agents.policies.rules import GreedyPolicy
from mrpp_agents.runs.checkpoint import BEST_FILE, CONFIG_FILE, load_network, read_run_config
from mrpp_agents.runs.runtime import check_device
from mrpp_env.config import OBSERVATION_EXTRAS, EnvConfig

NAMED_POLICIES: dict[str, Callable[[EnvConfig], Policy]] = {
    "expert": lambda config: ExpertPolicy(),
    "greedy": lambda config: GreedyPolicy(config),
    "greedy-safe": lambda config: GreedyPolicy(config, safe=True),
}
"""Policies known by a plain name → factory ``factory(config) -> Policy`` (``config`` is
the env's :class:`~mrpp_env.EnvConfig`): the expert and the rule baselines of
:mod:`mrpp_agents.policies.rules`. :func:`resolve_policy`, ``mrpp evaluate --policy NAME`` and
``--help`` pick them up."""

POLICIES: tuple[str, ...] = (*NAMED_POLICIES, *NETWORKS)

PolicySpec = Policy | Callable[..., Any] | str | os.PathLike
"""What :func:`resolve_policy` accepts (see the module docstring)."""


def policy_forms() -> str:
    """The accepted ``--policy`` forms, for messages and ``--help``."""
    names = ", ".join([*NAMED_POLICIES, *sorted(PRETRAINED)])
    return f"{names}, a run directory, FILE.py:ATTR or MODULE:ATTR"


def make_policy(name: str, hops: int = 2, device: str = "cpu", **options: Any) -> Policy:
    """A policy by name (see the module table); ``options`` go to :class:`PolicyNet`
    (a named policy takes only ``config=EnvConfig(...)``, the env it runs in)."""
    if name in NAMED_POLICIES:
        unknown = sorted(set(options) - {"config"})
        if unknown:
            raise ValueError(f"the {name} policy takes only a config option, got {unknown}")
        return NAMED_POLICIES[name](options.get("config") or EnvConfig())
    if name not in NETWORKS:
        raise ValueError(f"policy name must be one of {POLICIES}, got {name!r}")
    return TorchPolicy(PolicyNet(name, hops=hops, **options), device=check_device(device))


def resolve_run_dir(spec: str | os.PathLike, name: str = "run") -> Path:
    """The run directory named by ``spec``: a shipped pretrained name or a directory.

    Raises:
        ValueError: neither; the message starts with ``name`` (the caller's argument,
            e.g. ``"init"``) and lists the pretrained names.
    """
    if str(spec) in PRETRAINED:
        return pretrained_path(str(spec))
    path = Path(spec)
    if not path.is_dir():
        raise ValueError(
            f"{name} must be a run directory or one of {sorted(PRETRAINED)}, got {str(spec)!r}"
        )
    return path


def check_closed_loop(run_dir: str | os.PathLike, config: dict[str, Any] | None = None) -> None:
    """Refuse a run trained under the shuffled-neighbour control (its ``config.json``
    ``training.neighbours == "shuffled"``, :mod:`mrpp_agents.data.controls`): in closed
    loop it would hear its real neighbours, which it never did in training, so it is an
    open-loop control only. An error rather than a warning: no closed-loop number of
    such a network means what its name says. ``config``: the run's ``config.json`` if
    already read.

    Raises:
        ValueError: naming the run directory.
    """
    config = read_run_config(run_dir) if config is None else config
    training = config.get("training")
    if isinstance(training, dict) and training.get("neighbours") == "shuffled":
        raise ValueError(
            f"{Path(run_dir) / CONFIG_FILE}: trained with neighbours='shuffled', an "
            "open-loop control only (evaluate it with its own run's test metrics); it "
            "cannot run as a closed-loop policy, where it would hear its real neighbours"
        )


def load_policy(run_dir: str | os.PathLike, device: str = "cpu", which: str = BEST_FILE) -> Policy:
    """The trained policy of a run directory (:mod:`mrpp_agents.runs.checkpoint`) or of a
    shipped pretrained name (:data:`mrpp_agents.policies.pretrained.PRETRAINED`).

    A run trained on a data set with extra map channels (the own trail, the obstacle
    memory) records their fields (``trail_length``, ``memory_scale``: ``config.json``
    ``data``); the policy carries them as ``env_overrides`` so that an evaluation
    observes the channels.

    Raises:
        ValueError: the run was trained with shuffled neighbours (:func:`check_closed_loop`).
    """
    dev = check_device(device)
    path = resolve_run_dir(run_dir)
    config = read_run_config(path)
    check_closed_loop(path, config)
    net = load_network(path, which=which, device=dev)
    return TorchPolicy(net, device=dev, env_overrides=run_env_overrides(config))


def run_env_overrides(config: Mapping[str, Any]) -> dict[str, Any]:
    """The :class:`~mrpp_env.EnvConfig` fields a run's network needs, from its
    ``config.json`` (``config``): those of :data:`mrpp_env.config.OBSERVATION_EXTRAS`
    it recorded under ``data`` (``{"trail_length": T}`` for a run trained with the
    own-trail channel, ``{"memory_scale": S}`` with the obstacle memory), else ``{}``."""
    data = config.get("data") if isinstance(config.get("data"), dict) else {}
    return {name: data[name] for name in OBSERVATION_EXTRAS if name in data}


def _is_import_spec(text: str) -> bool:
    head, sep, attr = text.rpartition(":")
    if not sep or not head or not attr:
        return False
    return head.endswith(".py") or all(part.isidentifier() for part in head.split("."))


def load_object(spec: str) -> Any:
    """The object named by ``"path/to/file.py:ATTR"`` or ``"package.module:ATTR"``.

    Importing runs the file's or module's top-level code in this process: a spec is
    code to execute, not data (``mrpp evaluate --help`` and the README say so).

    A file is imported as a fresh module (named after the file and its path, registered
    in ``sys.modules`` so that its classes pickle within this process). ``ATTR`` may be
    dotted (``Class.factory``). A missing file, module or attribute is a ``ValueError``;
    an error raised while the file or module runs is the user's and propagates.
    """
    head, _, attr = spec.rpartition(":")
    if head.endswith(".py"):
        path = Path(head).expanduser().resolve()
        if not path.is_file():
            raise ValueError(f"policy file {head!r} of {spec!r} does not exist")
        digest = hashlib.sha1(str(path).encode()).hexdigest()[:8]
        name = f"mrpp_user_policy_{path.stem}_{digest}"
        module = sys.modules.get(name)
        if module is None:
            loader_spec = importlib.util.spec_from_file_location(name, path)
            if loader_spec is None or loader_spec.loader is None:
                raise ValueError(f"policy file {head!r} of {spec!r} cannot be imported")
            module = importlib.util.module_from_spec(loader_spec)
            sys.modules[name] = module
            try:
                loader_spec.loader.exec_module(module)
            except BaseException:
                del sys.modules[name]
                raise
    else:
        try:
            module = importlib.import_module(head)
        except ModuleNotFoundError as error:
            if error.name is not None and head.startswith(error.name):
                raise ValueError(f"policy module {head!r} of {spec!r} not found") from None
            raise
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"policy {spec!r}: {head!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    return obj


def _factory_call(obj: Callable[..., Any], config: EnvConfig) -> Callable[[], Any] | None:
    """How to call ``obj`` as a factory (with ``config=`` or nothing), or None if it
    needs other arguments (then it is a team function)."""
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return None
    if "config" in signature.parameters:
        try:
            signature.bind(config=config)
        except TypeError:
            return None
        return lambda: obj(config=config)
    try:
        signature.bind()
    except TypeError:
        return None
    return obj


def policy_from_object(obj: Any, config: EnvConfig | None = None, name: str = "") -> Policy:
    """A :class:`Policy` from a user's object.

    * a :class:`Policy` instance: itself;
    * a :class:`Policy` subclass or a factory (a callable that can be called with no
      arguments, or with only ``config=``, the env's :class:`~mrpp_env.EnvConfig`):
      called, and its result converted by the same rules (once);
    * any other callable: a team function ``fn(observations, infos)``
      (:class:`~mrpp_agents.policies.protocol.TeamFunctionPolicy`).

    Raises:
        ValueError: anything else, naming ``name`` (the spec it came from).
    """
    config = config or EnvConfig()
    label = f"policy {name!r}" if name else "policy"
    if isinstance(obj, Policy):
        return obj
    if callable(obj):
        make = _factory_call(obj, config)
        if make is None:
            return TeamFunctionPolicy(obj)
        made = make()
        if isinstance(made, Policy):
            return made
        if callable(made) and not isinstance(made, type):
            return TeamFunctionPolicy(made, name=getattr(obj, "__name__", None))
        raise ValueError(
            f"{label}: the factory {obj!r} returned {type(made).__name__}, "
            "not a Policy or a team function"
        )
    raise ValueError(
        f"{label}: {type(obj).__name__} is not a Policy, a Policy class, a factory or a "
        "team function fn(observations, infos)"
    )


def resolve_policy(
    spec: PolicySpec,
    config: EnvConfig | None = None,
    device: str = "cpu",
    which: str = BEST_FILE,
) -> Policy:
    """The :class:`Policy` named by ``spec`` (the order is in the module docstring).

    Args:
        spec: a Policy, a team function, a name, a run directory or an import spec.
        config: the env's config, given to named-policy factories and to factories
            that take ``config`` (default :class:`~mrpp_env.EnvConfig()`).
        device: where a trained network runs (checked: ``cuda`` without CUDA is a
            ``ValueError`` naming it).
        which: checkpoint file of a run directory.

    Returns:
        The policy, *not* wrapped in the safety layer (the caller decides).

    Raises:
        ValueError: ``spec`` matches no form (the message lists them), or names a
            file / module / attribute that does not exist, or a bad device;
            :class:`~mrpp_agents.runs.checkpoint.CheckpointError` (a ``ValueError``) for an
            unusable run directory.
    """
    config = config or EnvConfig()
    if isinstance(spec, Policy):
        return spec
    if callable(spec) and not isinstance(spec, (str, os.PathLike)):
        return policy_from_object(spec, config)
    if not isinstance(spec, (str, os.PathLike)):
        raise ValueError(
            f"policy must be a Policy, a team function or one of {policy_forms()}, "
            f"got {type(spec).__name__}"
        )
    text = str(spec)
    if text in NAMED_POLICIES:
        return NAMED_POLICIES[text](config)
    if text in PRETRAINED or Path(text).is_dir():
        return load_policy(text, device=device, which=which)
    if _is_import_spec(text):
        return policy_from_object(load_object(text), config, name=text)
    raise ValueError(f"policy must be {policy_forms()}; got {text!r}")
