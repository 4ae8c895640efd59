"""core/realtime.py: the deadline thread runs the cycle until stopped and never after; the GC
guard switches automatic collection off and back; the SCHED_FIFO probe says what it did.
(lock_memory is exercised by the node in the DDS tests, which report its outcome.)"""
from __future__ import annotations

import gc
import statistics
import sys
import threading
import time

import pytest

from lapcam_nodes.core.realtime import DeadlineLoop, GcGuard, LoopSettings, make_sleep_until, set_thread_fifo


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


@pytest.mark.timeout(60)
def test_early_wake_polls_the_end_of_the_wait_and_never_returns_early():
    plain, how_plain = make_sleep_until(0.0)
    early, how_early = make_sleep_until(0.010)
    assert "polled" in how_early and "polled" not in how_plain
    for fn, polls in ((plain, False), (early, True)):
        cpu = []
        for _ in range(5):
            t = time.monotonic_ns() + 20_000_000
            c0 = time.thread_time_ns()
            fn(t)
            cpu.append((time.thread_time_ns() - c0) * 1e-6)
            assert time.monotonic_ns() >= t                     # never before the deadline
        # polling the last 10 ms costs CPU time even on a busy machine; a sleep costs next to none
        assert (statistics.median(cpu) > 1.0) == polls, (polls, cpu)


@pytest.mark.timeout(60)
def test_early_wake_poll_lets_other_threads_have_the_gil():
    """The executor thread's callbacks must not wait behind the cycle thread's poll: with a 50 ms
    switch interval, a poll that kept the GIL would hold another thread's wake-up ~50 ms."""
    fn, _ = make_sleep_until(0.5)
    lat: list[float] = []
    stop = threading.Event()

    def other():
        while not stop.is_set() and len(lat) < 40:
            t = time.perf_counter()
            time.sleep(0.002)
            lat.append(time.perf_counter() - t - 0.002)

    old = sys.getswitchinterval()
    sys.setswitchinterval(0.05)
    th = threading.Thread(target=other)
    try:
        th.start()
        fn(time.monotonic_ns() + 400_000_000)           # all 400 ms of it polled
    finally:
        stop.set()
        th.join(10)
        sys.setswitchinterval(old)
    assert len(lat) >= 10 and statistics.median(lat) < 0.02, lat


def test_deadline_loop_keeps_the_early_wake_inside_half_a_period():
    assert "0.5 ms before" in DeadlineLoop(0.001, lambda: None, wake_early_s=1.0).sleep_how
    assert "polled" not in DeadlineLoop(0.01, lambda: None).sleep_how
