"""The loops' shared schedule: a period after the last deadline, an overrun counted when the clock
is past it, and a resume from now once the loop is far behind (no burst of catch-up steps)."""

from __future__ import annotations

import time

from deploy.timing import next_deadline

PERIOD_NS = 2_500_000


def test_on_time_the_schedule_keeps_its_phase():
    start = time.monotonic_ns() + 10 * PERIOD_NS
    assert next_deadline(start, PERIOD_NS) == (start + PERIOD_NS, False)


def test_a_little_late_counts_an_overrun_and_keeps_the_phase():
    behind = time.monotonic_ns() - 2 * PERIOD_NS
    deadline, overrun = next_deadline(behind, PERIOD_NS)
    assert overrun and deadline == behind + PERIOD_NS


def test_far_behind_resumes_from_now():
    before = time.monotonic_ns()
    deadline, overrun = next_deadline(before - 100 * PERIOD_NS, PERIOD_NS)
    assert overrun and before <= deadline <= time.monotonic_ns()
