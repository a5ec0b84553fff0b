"""Machine facts for the benchmarks: platform, CPUs, load average and the CPU time stolen by the hypervisor.

The benchmarks run on shared virtual machines whose speed drifts with the host's load, so every
result file records the load average (1, 5, 15 min) at the start and the end of the run and the
share of CPU time the hypervisor gave to other guests meanwhile (``steal`` in ``/proc/stat``),
which no load average shows. Use::

    from _machine import MachineProbe

    probe = MachineProbe()                    # at the start of the timed work
    ...
    result["machine"] = probe.info(torch=torch.__version__)   # at the end
    print(probe.summary())

``info()`` gives the keys the result files have always used: ``platform``, ``cpu_count``,
``python``, ``load_average_start``, ``load_average_end`` and ``cpu_steal_share`` (a fraction
0-1, or None where ``/proc/stat`` is missing), plus any extra keys passed in.
"""

from __future__ import annotations

import os
import platform
import resource
from pathlib import Path

__all__ = ["MachineProbe", "cpu_ticks", "steal_share", "cpu_seconds", "load_average"]


def cpu_ticks() -> tuple[int, int]:
    """(all ticks, stolen ticks) of the machine from /proc/stat: the hypervisor's share of a VM's
    CPUs that went to other guests, which no load average shows. (0, 0) where it is unreadable."""
    try:
        vals = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return sum(vals[:8]), vals[7] if len(vals) > 7 else 0


def steal_share(start: tuple[int, int]) -> float | None:
    """Share (0-1) of CPU time stolen by the hypervisor since ``start`` (from :func:`cpu_ticks`)."""
    total, steal = cpu_ticks()
    return (steal - start[1]) / (total - start[0]) if total > start[0] else None


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages (runnable processes), or [] where unavailable."""
    try:
        return list(os.getloadavg())
    except OSError:
        return []


def cpu_seconds(children: bool = False) -> float:
    """CPU seconds (user + system) of this process, plus its finished children's (e.g. ffmpeg)
    when ``children``: robust to other users' load in a way wall time is not."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    total = me.ru_utime + me.ru_stime
    if children:
        kids = resource.getrusage(resource.RUSAGE_CHILDREN)
        total += kids.ru_utime + kids.ru_stime
    return total


class MachineProbe:
    """Load average and CPU ticks at construction; :meth:`info` and :meth:`summary` at the end."""

    def __init__(self) -> None:
        self.load_start = load_average()
        self.ticks_start = cpu_ticks()

    def steal(self) -> float | None:
        """Share of CPU time stolen by the hypervisor since construction (0-1), or None."""
        return steal_share(self.ticks_start)

    def info(self, **extra) -> dict:
        """The result file's ``machine`` block: platform, CPUs, loads, stolen share, ``extra``."""
        return {
            "platform": platform.platform(),
            "cpu_count": os.cpu_count(),
            "python": platform.python_version(),
            **extra,
            "load_average_start": self.load_start,
            "load_average_end": load_average(),
            "cpu_steal_share": self.steal(),
        }

    def summary(self) -> str:
        """One line: load average (1 min) at start and now, stolen CPU share, CPU count."""
        end = load_average()
        parts = []
        if self.load_start:
            parts.append(f"load average at start {self.load_start[0]:.2f}")
        if end:
            parts.append(f"at end {end[0]:.2f}")
        steal = self.steal()
        if steal is not None:
            parts.append(f"{steal:.1%} of CPU time stolen by the hypervisor")
        return ", ".join(parts) + f" ({os.cpu_count()} CPUs)"
