"""What a fine-tuning resume needs, as tensors and plain values only (``last.pt``): the
PPO model's states and the RNG states, and how to restore them."""

from __future__ import annotations

import random
from collections import deque
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecMonitor

from mrpp_agents.rl.policy import (
    actor_state_dict,
)
from mrpp_agents.runs.checkpoint import CheckpointError, load_state


# --------------------------------------------------------------------------- resume state
def _rng_state() -> dict[str, Any]:
    """The global RNG states SB3 draws from (torch, numpy, random), as tensors."""
    _, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002 - SB3's generator
    version, words, gauss_next = random.getstate()
    return {
        "torch": torch.get_rng_state(),
        "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_initialized() else [],
        "numpy": {
            "keys": torch.from_numpy(keys.astype(np.int64)),
            "pos": int(pos),
            "has_gauss": int(has_gauss),
            "cached_gaussian": float(cached),
        },
        "random": {
            "version": int(version),
            "words": torch.tensor(words, dtype=torch.int64),
            "gauss_next": gauss_next,
        },
    }


def _set_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if state["cuda"] and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])
    n = state["numpy"]
    np.random.set_state(  # noqa: NPY002 - SB3's generator
        (
            "MT19937",
            n["keys"].numpy().astype(np.uint32),
            n["pos"],
            n["has_gauss"],
            n["cached_gaussian"],
        )
    )
    r = state["random"]
    random.setstate((r["version"], tuple(int(w) for w in r["words"].tolist()), r["gauss_next"]))


def _resume_state(model: PPO) -> dict[str, Any]:
    """``last.pt`` (module table): tensors and plain values only."""
    return {
        "algorithm": type(model).__name__,
        "model": actor_state_dict(model.policy),
        "policy": model.policy.state_dict(),
        "optimizer": model.policy.optimizer.state_dict(),
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(model._n_updates),
        "episode_num": int(model._episode_num),
        "ep_info_buffer": [
            {str(k): float(v) for k, v in info.items()} for info in (model.ep_info_buffer or [])
        ],
        "ep_success_buffer": [bool(v) for v in (model.ep_success_buffer or [])],
        "rng": _rng_state(),
    }


def _restore(model: PPO, state: Any, path: Path, venv: VecMonitor, seed: int) -> None:
    """Load a :func:`_resume_state` into a model rebuilt from the run's config."""
    try:
        if state["algorithm"] != type(model).__name__:
            raise ValueError(
                f"it holds a {state['algorithm']} state, the config builds {type(model).__name__}"
            )
        load_state(model.policy, state["policy"], f"{path} ['policy']")
        model.policy.optimizer.load_state_dict(state["optimizer"])
        model.num_timesteps = int(state["num_timesteps"])
        model._n_updates = int(state["n_updates"])
        model._episode_num = int(state["episode_num"])
        window = model._stats_window_size
        model.ep_info_buffer = deque(state["ep_info_buffer"], maxlen=window)
        model.ep_success_buffer = deque(state["ep_success_buffer"], maxlen=window)
        _set_rng_state(state["rng"])
    except CheckpointError:
        raise  # names the file and the tensor already
    except (KeyError, TypeError, ValueError, RuntimeError) as error:
        raise CheckpointError(
            f"{path}: not a resume state of this run ({str(error).splitlines()[0]})"
        ) from error
    venv.seed(seed + model.num_timesteps)
    model._last_obs = None  # force a reset with the new seeds (an episode is not saved)
