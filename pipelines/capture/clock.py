"""Clocks: the capture reads time and waits only through a clock object it is given.

``SystemClock`` is the laptop's clock. ``VirtualClock`` is a discrete-event clock for tests and
rehearsals: ``sleep`` runs the events due (a GPS sentence, a PPS edge, a camera writing its
file) in time order and returns at once, so a rehearsed hour takes seconds with no real sleep.

Two times are kept apart on purpose. ``now()`` is what the *host* reads (a laptop clock that is
off by seconds and drifts); the rig's ground truth is ``VirtualClock.true_time`` (UTC). Capture
code only ever sees ``now()``, so it has to get UTC from the GPS, as in the field.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections.abc import Callable

__all__ = ["Clock", "SystemClock", "VirtualClock"]


class Clock:
    """What the capture needs from a clock."""

    def now(self) -> float:
        """Host time, POSIX seconds (not trusted as UTC)."""
        raise NotImplementedError

    def sleep(self, seconds: float) -> None:
        raise NotImplementedError

    def sleep_until(self, host_time: float) -> None:
        """Sleep until ``now()`` reaches ``host_time`` (returns at once if it has)."""
        dt = host_time - self.now()
        if dt > 0:
            self.sleep(dt)

    def wait(self, predicate: Callable[[], bool], timeout: float, poll_s: float = 0.005) -> bool:
        """Wait until ``predicate()`` is true or ``timeout`` seconds pass; its last value."""
        deadline = self.now() + timeout
        while True:
            if predicate():
                return True
            left = deadline - self.now()
            if left <= 0:
                return False
            self.sleep(min(poll_s, left))


class SystemClock(Clock):
    """The host's clock (``time.time``) and real sleeping."""

    def now(self) -> float:
        return time.time()

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            time.sleep(seconds)


class VirtualClock(Clock):
    """A deterministic discrete-event clock.

    Parameters
    ----------
    start_utc : float
        True UTC (POSIX seconds) at creation.
    host_offset_s, host_drift_ppm : float
        The host clock reads ``utc + offset + drift * (utc - start)``: a laptop clock that is
        wrong and runs fast or slow, as one is in a field without network.
    """

    def __init__(self, start_utc: float, host_offset_s: float = 0.0,
                 host_drift_ppm: float = 0.0):
        self.start = float(start_utc)
        self.true_time = float(start_utc)
        self.offset = float(host_offset_s)
        self.rate = 1.0 + host_drift_ppm * 1e-6
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._order = itertools.count()
        self.events_run = 0

    # -- host view --------------------------------------------------------------------------
    def host_at(self, true_t: float) -> float:
        """The host reading at true time ``true_t``."""
        return self.start + self.offset + (true_t - self.start) * self.rate

    def true_at(self, host_t: float) -> float:
        """The true time at which the host reads ``host_t``."""
        return self.start + (host_t - self.start - self.offset) / self.rate

    def now(self) -> float:
        return self.host_at(self.true_time)

    def sleep(self, seconds: float) -> None:
        if seconds > 0:
            self.advance_to(self.true_time + seconds / self.rate)

    def wait(self, predicate: Callable[[], bool], timeout: float, poll_s: float = 0.005) -> bool:
        """Run events until ``predicate()`` holds or ``timeout`` (host seconds) passes.

        Checks after every event, so a virtual wait ends exactly when its condition comes true.
        """
        deadline = self.true_time + max(timeout, 0.0) / self.rate
        while True:
            if predicate():
                return True
            if not self._events or self._events[0][0] > deadline:
                self.advance_to(deadline)
                return bool(predicate())
            self._run_next()

    # -- events -----------------------------------------------------------------------------
    def call_at(self, true_t: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` when the true time reaches ``true_t`` (at once if it has passed)."""
        heapq.heappush(self._events, (max(float(true_t), self.true_time), next(self._order), fn))

    def call_later(self, seconds: float, fn: Callable[[], None]) -> None:
        self.call_at(self.true_time + seconds, fn)

    def advance_to(self, true_t: float) -> None:
        """Run every event due up to ``true_t``, in order, then set the time to ``true_t``."""
        while self._events and self._events[0][0] <= true_t:
            self._run_next()
        self.true_time = max(self.true_time, true_t)

    def _run_next(self) -> None:
        t, _, fn = heapq.heappop(self._events)
        self.true_time = max(self.true_time, t)
        self.events_run += 1
        fn()
