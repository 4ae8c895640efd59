"""What keeps a Python control cycle on time: absolute deadlines, its own thread, no GC inside.

ROS-free (the bench and the node share it), Linux-first with portable fallbacks.

Why each piece:
- Absolute deadlines (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`): a relative sleep
  adds the cycle's own duration and every wake-up delay to the next period; an absolute one
  keeps the grid, so lateness never accumulates. An rclpy timer on the executor thread
  also waits behind every subscription callback the executor happens to be running.
- Its own thread: the executor thread keeps the callbacks; the cycle thread only sleeps,
  computes and publishes. `sys.setswitchinterval` is lowered (0.5 ms) because a thread
  that wakes while the other holds the GIL waits up to one switch interval (5 ms default).
- No garbage collector in the loop: a collection triggered by an allocation in any thread
  stops every thread for its duration (ms with ROS loaded). Start-up objects are frozen
  (`gc.freeze`, never scanned again), automatic collection is off, and the owner runs
  `GcGuard.after_cycle()` once the cycle's outputs are sent: the young generations every
  `gc_period_s`, a full collection every `gc_full_period_s`, in the slack of the period.
- SCHED_FIFO (the cycle thread only) and `mlockall` (no page faults on the critical path)
  when the system grants them; `describe` strings say plainly when it does not.
- An early wake (`wake_early_s`): sleep to shortly before the deadline, then poll the clock to
  it. On a VM a vCPU that halted for the whole period runs the next few hundred microseconds
  slowly (the same cycle costs ~2x its back-to-back CPU time, benchmarks/controller.txt); a
  vCPU that is already running when the deadline comes does not. The poll yields the GIL on
  every turn, so the executor thread's callbacks are not held up; it costs wake_early_s of a
  core per period.
"""
from __future__ import annotations

import ctypes
import gc
import os
import resource
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
EINTR = 4
MCL_CURRENT, MCL_FUTURE = 1, 2


@dataclass
class LoopSettings:
    """The cycle's real-time settings (node parameters loop.*, config/controller.yaml)."""

    own_thread: bool = True            # wall time: the cycle on its own thread with absolute deadlines
                                       # (sim time always uses a ROS timer: the loop follows /clock)
    lock_memory: bool = True           # mlockall(MCL_CURRENT | MCL_FUTURE) when permitted
    gc_period_s: float = 1.0           # young-generation collection after a cycle, this often
    gc_full_period_s: float = 60.0     # full collection after a cycle, this often (0: never)
    switch_interval_s: float = 0.0005  # sys.setswitchinterval while the loop runs (bounds the GIL wait)
    wake_early_s: float = 0.001        # wake this long before each deadline and poll the clock to it (0: off)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _libc():
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True)
    except OSError:
        return None


_LIBC = _libc()


def make_sleep_until(wake_early_s: float = 0.0) -> tuple[Callable[[int], None], str]:
    """(sleep_until(t_ns on CLOCK_MONOTONIC), how): clock_nanosleep TIMER_ABSTIME when libc has it,
    to `wake_early_s` before t_ns and the rest polled (module docstring). The ctypes call and
    the poll's sched_yield release the GIL. Never returns before t_ns."""
    fn = getattr(_LIBC, "clock_nanosleep", None) if _LIBC is not None else None
    if fn is not None:
        fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.c_void_p]
        ts = _Timespec()
        ref = ctypes.byref(ts)

        def sleep(t_ns: int) -> None:
            ts.tv_sec, ts.tv_nsec = divmod(t_ns, 1_000_000_000)
            while fn(CLOCK_MONOTONIC, TIMER_ABSTIME, ref, None) == EINTR:
                pass

        how = "clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)"
    else:
        def sleep(t_ns: int) -> None:
            dt = (t_ns - time.monotonic_ns()) * 1e-9
            if dt > 0:
                time.sleep(dt)

        how = "time.sleep(deadline - now) (clock_nanosleep unavailable: relative sleep)"
    early_ns = int(round(max(0.0, wake_early_s) * 1e9))
    if early_ns == 0:
        return sleep, how
    now, yield_ = time.monotonic_ns, os.sched_yield

    def sleep_until(t_ns: int) -> None:
        sleep(t_ns - early_ns)
        while now() < t_ns:
            yield_()

    return sleep_until, f"{how} to {early_ns / 1e6:g} ms before the deadline, then the clock polled"


def set_thread_fifo(priority: int) -> str:
    """SCHED_FIFO for the calling thread (Linux: pid 0 is the calling thread)."""
    if priority <= 0:
        return "cycle thread: normal scheduling (realtime_priority 0)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        return f"cycle thread: SCHED_FIFO priority {priority}"
    except (PermissionError, OSError, AttributeError) as e:
        return (f"cycle thread: SCHED_FIFO {priority} NOT granted ({e}): normal scheduling, "
                f"period figures will include preemption by other processes")


def lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE) when it cannot starve the process: only as root or with
    an unlimited RLIMIT_MEMLOCK (with a small limit, MCL_FUTURE would make later allocations fail)."""
    if _LIBC is None or not hasattr(_LIBC, "mlockall"):
        return "memory NOT locked: mlockall unavailable"
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    if os.geteuid() != 0 and soft != resource.RLIM_INFINITY:
        return (f"memory NOT locked: RLIMIT_MEMLOCK is {soft // 1024} KiB and not root "
                f"(page faults possible on the cycle path)")
    if _LIBC.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        err = ctypes.get_errno()
        return f"memory NOT locked: mlockall failed ({os.strerror(err)})"
    return "memory locked (mlockall current + future)"


class GcGuard:
    """The collector out of the cycle (module docstring). `start()` once set-up is done,
    `after_cycle()` after each cycle's outputs are sent, `stop()` to restore."""

    def __init__(self, period_s: float, gc_period_s: float, gc_full_period_s: float):
        self.every = max(1, round(gc_period_s / period_s)) if gc_period_s > 0 else 0
        self.full_every = max(1, round(gc_full_period_s / period_s)) if gc_full_period_s > 0 else 0
        self._n = 0
        self.was_enabled = gc.isenabled()
        self.last_ms = 0.0               # wall time of the last collection (reported)
        self.max_ms = 0.0

    def start(self) -> None:
        gc.collect()
        gc.freeze()
        gc.disable()

    def after_cycle(self) -> None:
        self._n += 1
        gen = -1
        if self.full_every and self._n % self.full_every == 0:
            gen = 2
        elif self.every and self._n % self.every == 0:
            gen = 1
        if gen >= 0:
            t0 = time.perf_counter()
            gc.collect(gen)
            self.last_ms = 1e3 * (time.perf_counter() - t0)
            self.max_ms = max(self.max_ms, self.last_ms)

    def stop(self) -> None:
        gc.unfreeze()
        if self.was_enabled:
            gc.enable()


class DeadlineLoop:
    """Calls `cycle()` every `period_s` on its own thread, woken at absolute deadlines.

    A cycle that overruns whole periods skips them (the grid is kept, lateness does not pile
    up); `skipped` counts them. `on_start` runs first on the thread (e.g. set_thread_fifo)."""

    def __init__(self, period_s: float, cycle: Callable[[], None],
                 on_start: Callable[[], None] | None = None, name: str = "cycle", wake_early_s: float = 0.0):
        self.period_ns = int(round(period_s * 1e9))
        self.cycle = cycle
        self.on_start = on_start
        self.sleep_until, self.sleep_how = make_sleep_until(min(wake_early_s, 0.5 * period_s))
        self.skipped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._old_switch = sys.getswitchinterval()
        self.error: BaseException | None = None

    def start(self, switch_interval_s: float = 0.0005) -> None:
        if switch_interval_s > 0:
            sys.setswitchinterval(switch_interval_s)
        self._thread.start()

    def _run(self) -> None:
        if self.on_start is not None:
            self.on_start()
        deadline = time.monotonic_ns() + self.period_ns
        while not self._stop.is_set():
            self.sleep_until(deadline)
            if self._stop.is_set():
                break
            try:
                self.cycle()
            except BaseException as e:   # the owner's cycle catches its own errors; this is the last line
                self.error = e
                return
            deadline += self.period_ns
            now = time.monotonic_ns()
            if now > deadline:
                missed = (now - deadline) // self.period_ns + 1
                self.skipped += missed
                deadline += missed * self.period_ns

    def stop(self, timeout: float = 1.0) -> bool:
        """Stop and join; True when the thread has ended (no cycle runs after this returns)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        sys.setswitchinterval(self._old_switch)
        return not self._thread.is_alive()

    @property
    def running(self) -> bool:
        return self._thread.is_alive()
