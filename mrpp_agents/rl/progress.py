"""Progress bars of fine-tuning: the training bar (its rate excludes validation) and
a policy wrapper that moves the validation bar every team step."""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any

from tqdm.auto import tqdm

from mrpp_agents.policies.protocol import Policy


# --------------------------------------------------------------------------- progress
class _TrainingBar:
    """The ``finetune`` bar over training team steps. :meth:`paused` keeps a validation
    out of its elapsed time, rate and ETA (tqdm's ``unpause`` restarts its clock)."""

    def __init__(self, total: int, initial: int, enabled: bool, **kwargs: Any) -> None:
        self.bar = tqdm(
            total=total,
            initial=min(initial, total),
            desc="finetune",
            unit="step",
            disable=not enabled,
            **kwargs,
        )

    def update(self, steps: int) -> None:
        self.bar.update(steps)

    @contextmanager
    def paused(self, what: str = "validating"):
        self.bar.set_postfix_str(what)
        try:
            yield
        finally:
            self.bar.set_postfix_str("", refresh=False)
            self.bar.unpause()

    def close(self) -> None:
        self.bar.close()


class _Ticking(Policy):
    """``policy`` unchanged, moving ``bar`` one step per team decision.

    The bar counts ``maps × max_cycles`` steps (an upper bound: an episode that ends
    early jumps to its map's end), with ``map k/M`` beside it.
    """

    def __init__(self, policy: Policy, bar: tqdm, max_cycles: int, maps: int) -> None:
        self.policy, self.bar, self.max_cycles, self.maps = policy, bar, max_cycles, maps
        self.map, self.steps = 0, 0

    def _finish_map(self) -> None:
        if self.map:
            self.bar.update(max(0, self.max_cycles - self.steps))
        self.steps = 0

    def reset(self) -> None:
        self._finish_map()
        self.map += 1
        self.bar.set_postfix_str(f"map {self.map}/{self.maps}", refresh=False)
        self.policy.reset()

    def close(self) -> None:
        self._finish_map()

    def scores(self, observations, graph, infos):
        return self.policy.scores(observations, graph, infos)

    def __call__(self, observations, infos):
        actions = self.policy(observations, infos)
        self.steps += 1
        self.bar.update(1)
        return actions
