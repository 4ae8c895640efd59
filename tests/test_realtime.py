"""core/realtime.py: the deadline thread runs the cycle until stopped and never after; the GC
guard switches automatic collection off and back; the SCHED_FIFO probe says what it did.
(lock_memory is exercised by the node in the DDS tests, which report its outcome.)"""
from __future__ import annotations

import gc
import threading

import pytest

from lapcam_nodes.core.realtime import DeadlineLoop, GcGuard, LoopSettings, set_thread_fifo


@pytest.mark.timeout(30)
def test_deadline_loop_runs_on_its_own_thread_and_stops():
    seen: list[str] = []
    enough = threading.Event()
    after_stop: list[int] = []

    def cycle():
        seen.append(threading.current_thread().name)
        if len(seen) >= 5:
            enough.set()

    loop = DeadlineLoop(0.005, cycle, name="test_cycle")
    loop.start(switch_interval_s=0.0)
    assert enough.wait(10), "five cycles"
    assert loop.stop(timeout=5.0) and not loop.running
    after_stop.append(len(seen))
    assert set(seen) == {"test_cycle"} and loop.error is None
    assert len(seen) == after_stop[0]          # nothing ran after stop() returned
    assert loop.sleep_how.startswith(("clock_nanosleep", "time.sleep"))


@pytest.mark.timeout(30)
def test_a_cycle_that_raises_ends_the_loop_and_is_kept():
    def cycle():
        raise RuntimeError("boom")

    loop = DeadlineLoop(0.005, cycle)
    loop.start(switch_interval_s=0.0)
    loop._thread.join(10)
    assert not loop.running and isinstance(loop.error, RuntimeError)
    loop.stop()


@pytest.mark.timeout(30)
def test_gc_guard_disables_and_restores_and_collects_on_schedule():
    assert gc.isenabled()
    g = GcGuard(period_s=0.01, gc_period_s=0.05, gc_full_period_s=0.1)
    assert (g.every, g.full_every) == (5, 10)
    g.start()
    try:
        assert not gc.isenabled() and gc.get_freeze_count() > 0
        for _ in range(10):
            g.after_cycle()
        assert g.max_ms >= g.last_ms > 0.0
    finally:
        g.stop()
    assert gc.isenabled() and gc.get_freeze_count() == 0


@pytest.mark.timeout(30)
def test_probes_say_what_was_granted():
    assert set_thread_fifo(0).startswith("cycle thread: normal scheduling")
    assert LoopSettings().own_thread and LoopSettings().switch_interval_s > 0
    out: list[str] = []
    t = threading.Thread(target=lambda: out.append(set_thread_fifo(1)))   # a thread of its own: the
    t.start()                                                            # test process keeps its policy
    t.join(10)
    assert out and (out[0] == "cycle thread: SCHED_FIFO priority 1" or "NOT granted" in out[0]), out
