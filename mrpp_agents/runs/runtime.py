"""Where torch runs: its thread count for a block (:func:`torch_threads`) and a checked
device (:func:`check_device`). Shared by training, evaluation, DAgger and fine-tuning,
so none of them imports another for these."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from typing import Any


@contextlib.contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(threads)`` (restored afterwards).

    Does nothing when ``threads`` is None or torch was never imported (a numpy policy).
    """
    torch = sys.modules.get("torch")
    if threads is None or torch is None:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def check_device(device: Any, owner: str = "device") -> Any:
    """``device`` as a ``torch.device``; ``ValueError`` naming ``owner`` when it is not a
    device or names CUDA on a machine (or torch build) without it."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(
            f"{owner} must be a torch device such as cpu, cuda or cuda:1, got {device!r}"
        ) from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        build = (
            f"torch {torch.__version__} is a CPU-only build"
            if torch.version.cuda is None
            else "no CUDA GPU is visible"
        )
        raise ValueError(f"{owner}={device!r} but CUDA is not available ({build}); use cpu")
    return dev


def cpu_has_native_bfloat16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX512-BF16 or AMX tiles, as torch's
    CPU capability checks report). Without it bfloat16 autocast is emulated: a CNN
    training step on an AVX2-only 2-core EPYC took 10 s with ``amp`` against 0.75 s
    without (13x slower; the ``walls-grid`` learning-curve runs of issue 28)."""
    import torch

    checks = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in checks)
