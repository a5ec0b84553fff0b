"""How many intra-op threads torch should use for a pipeline run, and a scope that sets them.

Measured on 2 CPU cores, 30 s of dance (``benchmarks/bench_generate.py --threads 1,2 [--busy]``,
``benchmarks/results/generate_threads_{quiet,busy}.json``): the bundled teacher took 6.13 s on one
thread and 4.28 s on two on a quiet machine, but 7.01 s and 14.38 s beside one CPU-bound process:
its small ops (50-token windows, d = 128) wait for a descheduled sibling thread. So the pipeline
looks at the machine when a call starts (:func:`busy_cpus`, 50 ms of ``/proc/stat``) and gives
torch the cores nobody else is using (at most :data:`MAX_THREADS`, at least 1). ``LMDPipeline``
applies :func:`auto_num_threads` inside each call and restores torch's setting afterwards;
``pipe.num_threads = N`` fixes it (None: leave torch's setting alone).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["MAX_THREADS", "auto_num_threads", "busy_cpus", "cpu_count", "intra_op_threads"]

MAX_THREADS = 8


def cpu_count() -> int:
    """CPUs this process may use (its affinity mask)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def _jiffies() -> tuple[int, int] | None:
    """(busy jiffies of the whole machine, of this process) from /proc; None elsewhere."""
    try:
        with open("/proc/stat") as f:
            cpu = [int(v) for v in f.readline().split()[1:]]
        with open("/proc/self/stat") as f:
            mine = f.read().rsplit(")", 1)[1].split()
    except (OSError, ValueError, IndexError):
        return None
    busy = sum(cpu) - cpu[3] - (cpu[4] if len(cpu) > 4 else 0)  # all but idle and iowait
    return busy, int(mine[11]) + int(mine[12])  # this process's utime + stime


_LAST: dict[str, float] = {}  # the last measurement and when it was taken


def busy_cpus(sample_s: float = 0.05, max_age_s: float = 2.0) -> float:
    """How many CPUs other processes keep busy right now (0 where /proc is not there). A
    measurement younger than ``max_age_s`` is reused, so back-to-back calls do not each wait
    ``sample_s`` (0 forces a new one)."""
    now = time.monotonic()
    if max_age_s > 0 and "at" in _LAST and now - _LAST["at"] < max_age_s:
        return _LAST["busy"]
    busy = _measure_busy(sample_s)
    _LAST.update(at=time.monotonic(), busy=busy)
    return busy


def _measure_busy(sample_s: float) -> float:
    a, t0 = _jiffies(), time.monotonic()
    time.sleep(sample_s)
    b, t1 = _jiffies(), time.monotonic()
    if a is None or b is None:
        return 0.0
    ticks = os.sysconf("SC_CLK_TCK") * (t1 - t0)
    return max(0.0, ((b[0] - a[0]) - (b[1] - a[1])) / max(ticks, 1e-9))


def auto_num_threads(
    device: torch.device | str = "cpu", cpus: int | None = None, busy: float | None = None
) -> int | None:
    """Intra-op threads on ``device`` now: the CPUs other processes leave free (at least one, at
    most :data:`MAX_THREADS`); None off the CPU (the threads then only feed the GPU and torch's
    own choice stands).

    Args:
        device: where the model runs.
        cpus: CPUs this process may use (default: its affinity mask).
        busy: CPUs kept busy by other processes (default: measured now, :func:`busy_cpus`).
    """
    if torch.device(device).type != "cpu":
        return None
    cpus = cpu_count() if cpus is None else max(1, int(cpus))
    busy = busy_cpus() if busy is None else float(busy)
    return max(1, min(MAX_THREADS, cpus - int(round(busy))))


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
