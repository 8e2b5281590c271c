"""One deadline per plan request, from which every part of planning takes its budget.

The operator's `time_limit_s` is the time until the answer, not the engine's search time: the
compile, the engine, the bound, decoding, checking and a diagnosis all come out of it. Times are
`time.monotonic()` seconds, which on Linux is one clock for every process of the machine, so a
server can hand its request's deadline to the child process that plans.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass

# what decoding, checking and building the plan document take after the engine stops, by size:
# measured about 0.25 ms per task for decode + check at 200-1,000 tasks on a loaded 2-core
# machine; the reserve is twice that so a busy machine still answers in time
FINISH_BASE_S = 0.08
FINISH_PER_TASK_S = 0.0003
FINISH_CHART_PER_TASK_S = 0.002
MIN_ENGINE_S = 0.05  # an engine always gets this much, even when the deadline is (nearly) past


@dataclass(frozen=True)
class Deadline:
    at: float  # time.monotonic() by which the answer is due

    @classmethod
    def after(cls, seconds: float, start: float | None = None) -> Deadline:
        return cls((time.monotonic() if start is None else start) + max(0.0, float(seconds)))

    def left(self) -> float:
        return max(0.0, self.at - time.monotonic())

    def expired(self) -> bool:
        return time.monotonic() >= self.at

    def earlier(self, seconds: float) -> Deadline:
        """This deadline moved `seconds` earlier (a reserve kept back for what comes after)."""
        return Deadline(self.at - seconds)


def finish_reserve_s(n_tasks: int, charted: bool = False) -> float:
    """Seconds kept back from the engine for decoding, checking and the plan document; a mission
    with a chart is checked against it too (every path's depth every 5 m, its keep-out areas,
    each survey's workable part: 1,000 tasks, 1.2 s on a quiet machine, 4 s at load 10)."""
    return FINISH_BASE_S + (FINISH_PER_TASK_S + (FINISH_CHART_PER_TASK_S if charted else 0.0)) * max(0, n_tasks)


def engine_budget_s(deadline: Deadline, n_tasks: int, charted: bool = False) -> float:
    """The engine's time limit: what is left of the deadline, less the finishing reserve."""
    return max(MIN_ENGINE_S, deadline.left() - finish_reserve_s(n_tasks, charted))


def process_age_s() -> float:
    """Seconds since this process started (so a CLI's deadline counts its own start-up).

    Linux: /proc/self/stat's start time is in clock ticks since boot (CLOCK_BOOTTIME). Elsewhere,
    or if that cannot be read, 0.
    """
    try:
        with open("/proc/self/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        start_ticks = int(fields[19])  # field 22 of stat(5); fields[0] is field 3
        age = time.clock_gettime(time.CLOCK_BOOTTIME) - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0
    return max(0.0, age)
