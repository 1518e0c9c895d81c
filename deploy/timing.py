"""Monotonic-deadline waiting shared by the deploy node and the sim bridge: sleep until shortly
before the deadline (the OS wakes us late by tens to hundreds of microseconds), then spin. The
spin yields the CPU on every turn, so that on a small machine the Zenoh I/O threads that deliver
the next message are not starved by the spinning loop."""

from __future__ import annotations

import os
import time

import numpy as np


def sleep_until(deadline_ns: int, spin_ns: int) -> int:
    """Block until CLOCK_MONOTONIC reaches `deadline_ns`; returns the wake-up time (ns)."""
    remaining_ns = deadline_ns - time.monotonic_ns()
    if remaining_ns > spin_ns:
        time.sleep((remaining_ns - spin_ns) * 1e-9)
    while (now := time.monotonic_ns()) < deadline_ns:
        os.sched_yield()
    return now


def next_deadline(deadline_ns: int, period_ns: int) -> tuple[int, bool]:
    """The deadline a period after `deadline_ns`, and whether the clock is already past it (an
    overrun). Far behind (a stalled machine) the schedule resumes from now rather than bursting to
    catch up."""
    next_ns = deadline_ns + period_ns
    now = time.monotonic_ns()
    if now <= next_ns:
        return next_ns, False
    return (now if now - next_ns > 4 * period_ns else next_ns), True


def request_realtime(priority: int | None) -> str:
    """Run the calling thread (and the threads it starts afterwards, e.g. Zenoh's) under
    SCHED_FIFO at `priority` (1-99) when the OS allows it; returns what was obtained. Call it
    before opening the Zenoh session."""
    if not priority:
        return "normal scheduling"
    if not 1 <= priority <= 99:
        raise ValueError(f"real-time priority {priority} is out of range: accepted values are 1 to 99 (--rt-priority)")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        return f"normal scheduling (SCHED_FIFO {priority} refused: {err.strerror})"
    return f"SCHED_FIFO priority {priority}"


def latency_summary_ms(values_ns: list[int]) -> dict[str, float]:
    """{samples, p50, p99, max} in ms of durations in ns; {} when there are none."""
    if not values_ns:
        return {}
    arr = np.array(values_ns, dtype=np.float64) * 1e-6
    p50, p99 = np.percentile(arr, [50, 99])
    return {
        "samples": len(arr),
        "p50": round(float(p50), 4),
        "p99": round(float(p99), 4),
        "max": round(float(arr.max()), 4),
    }
