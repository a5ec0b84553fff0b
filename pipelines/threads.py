"""How many intra-op threads torch should use for a pipeline run, and a scope that sets them.

Measured on 2 CPU cores (``benchmarks/bench_generate.py --threads 1,2 --busy``): the bundled
denoisers (2.2 M parameters) run small ops (50-token windows, d = 128) where a second thread saves
little on a quiet machine and costs a lot on a busy one (each op waits for a descheduled sibling
thread). So small models run on one thread, larger ones on the cores there are (at most 8).
``LMDPipeline`` applies :func:`auto_num_threads` inside each call and restores torch's setting
afterwards; ``pipe.num_threads = N`` overrides it (0 or None: leave torch's setting alone).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["SMALL_MODEL_PARAMETERS", "auto_num_threads", "intra_op_threads"]

#: Below this many parameters a model runs on one intra-op thread on the CPU.
SMALL_MODEL_PARAMETERS = 20_000_000


def _cpus() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def auto_num_threads(
    num_parameters: int, device: torch.device | str = "cpu", cpus: int | None = None
) -> int | None:
    """Intra-op threads for a model of ``num_parameters`` on ``device``; None off the CPU (the
    threads then only feed the GPU and torch's own choice stands).

    Args:
        num_parameters: the denoiser's parameter count.
        device: where it runs.
        cpus: CPUs this process may use (default: its affinity mask).
    """
    if torch.device(device).type != "cpu":
        return None
    cpus = _cpus() if cpus is None else max(1, int(cpus))
    if num_parameters < SMALL_MODEL_PARAMETERS:
        return 1
    return min(cpus, 8)


@contextmanager
def intra_op_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)``, then restore the previous count; ``n``
    None or 0 leaves it alone."""
    if not n:
        yield
        return
    before = torch.get_num_threads()
    if n != before:
        torch.set_num_threads(int(n))
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)
