"""Bounded hand-off from the DDS callbacks to one writer thread, with counted drops.

Why: writing (chunk compression, the disk) must never block the thread that takes
samples from DDS, and a disk slower than the stream must never turn into unbounded
memory. Messages wait in a queue limited in bytes and in count; when it is full the
newest message is dropped and counted per topic (the bag then says how many, and the
recorder's DDS sequence accounting still counts what DDS itself lost). The writer
thread also runs per-topic transforms (e.g. JPEG-compressing an image), so that work
runs beside the DDS thread instead of in it (zstd and OpenCV release the GIL).

``write_limit_bytes_s`` caps how fast the thread hands bytes to the writer (0: no
cap). It stands in for a slow disk in tests and benchmarks, and can keep a recorder
from saturating a shared disk.
"""
from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

log = logging.getLogger(__name__)

__all__ = ["WriteQueue", "QueueStats", "DEFAULT_MAX_BYTES", "DEFAULT_MAX_MESSAGES"]

DEFAULT_MAX_BYTES = 256 * 1024 * 1024  # about 9 s of a 640x480 rgb8 stream at 30 fps
DEFAULT_MAX_MESSAGES = 100_000

Transform = Callable[[bytes], bytes]


@dataclass
class QueueStats:
    """Per-topic counts of one WriteQueue (topic = the bag topic written)."""

    written: dict[str, int] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)   # queue full: never written
    failed: dict[str, int] = field(default_factory=dict)    # transform or write raised
    bytes_in: int = 0          # bytes handed to put() and accepted
    bytes_written: int = 0     # bytes handed to the writer (after transforms)
    peak_bytes: int = 0        # most bytes waiting at once
    peak_messages: int = 0

    def summary(self) -> dict[str, Any]:
        return {"written": sum(self.written.values()), "dropped": sum(self.dropped.values()),
                "failed": sum(self.failed.values()), "peak_queued_bytes": self.peak_bytes,
                "peak_queued_messages": self.peak_messages, "bytes_in": self.bytes_in,
                "bytes_written": self.bytes_written}


class WriteQueue:
    """``put()`` from any thread; one daemon thread calls ``writer.write`` in order.

    ``writer`` is anything with ``write(topic, data, log_time_ns, publish_time_ns)``
    (a BagWriter). ``put`` never blocks: it returns False, and counts a drop, when
    ``max_bytes`` or ``max_messages`` would be exceeded.
    """

    def __init__(self, writer: Any, max_bytes: int = DEFAULT_MAX_BYTES,
                 max_messages: int = DEFAULT_MAX_MESSAGES, write_limit_bytes_s: float = 0.0) -> None:
        if max_bytes <= 0 or max_messages <= 0:
            raise ValueError("max_bytes and max_messages must be positive")
        self.writer = writer
        self.max_bytes = int(max_bytes)
        self.max_messages = int(max_messages)
        self.write_limit = float(write_limit_bytes_s)
        self.stats = QueueStats()
        self._q: collections.deque = collections.deque()
        self._bytes = 0
        self._cv = threading.Condition()
        self._closing = False
        self._busy = False
        self._warned: set[str] = set()
        self._limit_t0: float | None = None
        self._limit_sent = 0
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    @property
    def queued_bytes(self) -> int:
        return self._bytes

    @property
    def queued_messages(self) -> int:
        return len(self._q)

    def put(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
            transform: Transform | None = None) -> bool:
        n = len(data)
        with self._cv:
            if self._closing:
                raise RuntimeError("write queue is closed")
            if self._bytes + n > self.max_bytes or len(self._q) >= self.max_messages:
                self.stats.dropped[topic] = self.stats.dropped.get(topic, 0) + 1
                return False
            self._q.append((topic, data, log_time_ns, publish_time_ns, transform))
            self._bytes += n
            self.stats.bytes_in += n
            self.stats.peak_bytes = max(self.stats.peak_bytes, self._bytes)
            self.stats.peak_messages = max(self.stats.peak_messages, len(self._q))
            self._cv.notify()
        return True

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._q and not self._closing:
                    self._cv.wait()
                if not self._q:
                    return
                item = self._q.popleft()
                self._busy = True
            topic, data, t_ns, pub_ns, transform = item
            try:
                out = transform(data) if transform is not None else data
                self._throttle(len(out))
                self.writer.write(topic, out, t_ns, publish_time_ns=pub_ns)
                self.stats.written[topic] = self.stats.written.get(topic, 0) + 1
                self.stats.bytes_written += len(out)
            except Exception as exc:  # a bad image, a full disk: counted, logged once per topic
                self.stats.failed[topic] = self.stats.failed.get(topic, 0) + 1
                if topic not in self._warned:
                    self._warned.add(topic)
                    log.error("%s: message not written (%s: %s); further failures on this topic "
                              "are only counted", topic, type(exc).__name__, exc)
            finally:
                with self._cv:
                    self._bytes -= len(data)
                    self._busy = False
                    self._cv.notify_all()

    def _throttle(self, n: int) -> None:
        if self.write_limit <= 0:
            return
        now = time.monotonic()
        if self._limit_t0 is None:
            self._limit_t0 = now
        self._limit_sent += n
        ahead = self._limit_sent / self.write_limit - (now - self._limit_t0)
        if ahead > 0:
            time.sleep(ahead)

    def drain(self, timeout: float | None = None) -> bool:
        """Wait until everything queued so far is written; False on timeout."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while self._q or self._busy:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(left)
        return True

    def close(self, timeout: float | None = None) -> int:
        """Stop taking messages, write what is queued (up to ``timeout`` s), stop the thread.

        Returns how many queued messages were left unwritten (counted as dropped)."""
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        self._thread.join(timeout)
        left = 0
        with self._cv:
            if self._thread.is_alive():  # timed out: the rest is not written
                while self._q:
                    topic = self._q.popleft()[0]
                    self.stats.dropped[topic] = self.stats.dropped.get(topic, 0) + 1
                    left += 1
        return left
