"""The GPS receiver on its serial port: bytes read as they arrive, PPS edges stamped on a
modem line (:class:`PpsWatcher`), both fed to the clock model (:class:`.model.GpsClock`)."""

from __future__ import annotations

import contextlib
import fcntl
import struct
import termios
import threading
from collections import deque

from ..clock import Clock
from ..nmea import LineReader
from ..ports import PortError
from ..ubx import UbxReader
from .config import GpsConfig, TimeStamp
from .model import GpsClock

__all__ = ["PpsWatcher", "GpsReceiver"]

_LINES = {"DCD": ("cd", termios.TIOCM_CD), "CTS": ("cts", termios.TIOCM_CTS)}


class PpsWatcher:
    """Stamps PPS edges on a modem line with the host clock.

    On a :class:`~pipelines.capture.ports.VirtualPort` it registers a line listener. On a real
    port it runs a thread blocked in ``TIOCMIWAIT`` (Linux), stamping each change as it wakes;
    where that ioctl is missing it samples the line at 2 kHz.
    """

    def __init__(self, port, config: GpsConfig, clock: Clock, gps: GpsClock):
        self.port = port
        self.attr, self.mask = _LINES[config.pps_line]
        self.on_level = config.pps_polarity == "assert"
        self.clock = clock
        self.gps = gps
        self._queue: deque[float] = deque()
        self._stop = threading.Event()
        self._thread = None
        if hasattr(port, "add_line_listener"):
            port.add_line_listener(self._virtual)
        else:
            self._thread = threading.Thread(target=self._run, name="pps", daemon=True)
            self._thread.start()

    def _virtual(self, line: str, level: bool) -> None:
        if line == self.attr and level == self.on_level:
            self._queue.append(self.clock.now())

    def _run(self) -> None:  # pragma: no cover - needs a real port with a PPS signal
        last = None
        use_ioctl = hasattr(self.port, "fileno")
        while not self._stop.is_set():
            try:
                if use_ioctl:
                    try:
                        fcntl.ioctl(self.port.fileno(), termios.TIOCMIWAIT, self.mask)
                    except OSError:
                        use_ioctl = False
                        continue
                    t = self.clock.now()
                    bits = struct.unpack("I", fcntl.ioctl(
                        self.port.fileno(), termios.TIOCMGET, struct.pack("I", 0)))[0]
                    level = bool(bits & self.mask)
                else:
                    self._stop.wait(0.0005)
                    t = self.clock.now()
                    level = bool(getattr(self.port, self.attr))
            except (OSError, PortError, ValueError, TypeError):
                return
            if level != last and level == self.on_level:
                self._queue.append(t)
            last = level

    def drain(self) -> None:
        while self._queue:
            self.gps.on_edge(self._queue.popleft())

    def close(self) -> None:
        self._stop.set()
        with contextlib.suppress(Exception):
            if hasattr(self.port, "add_line_listener") and self._virtual in self.port._listeners:
                self.port._listeners.remove(self._virtual)


class GpsReceiver:
    """The GPS on its serial port: reads what has arrived, stamps PPS edges, keeps the model.

    ``poll()`` never blocks; call it often (the capture does, every ``poll_s`` while it waits).
    It never raises for what the receiver sends: a bad sentence is counted, a sentence the model
    cannot use is a logged ``gps_fault`` event; a failing port goes to the link (reopened with
    backoff).
    The clock model survives an unplugged receiver (it holds over) and resumes on replug.
    """

    def __init__(self, link, config: GpsConfig, clock: Clock):
        self.link = link
        self.config = config
        self.clock = clock
        self.model = GpsClock(config)
        self._watcher: PpsWatcher | None = None
        self._generation = -1

    def poll(self) -> None:
        port = self.link.port()
        now = self.clock.now()
        if port is not None:
            try:
                if self.link.generation != self._generation:
                    self._generation = self.link.generation
                    if self._watcher is not None:
                        self._watcher.close()
                    self._watcher = (PpsWatcher(port, self.config, self.clock, self.model)
                                     if self.config.pps_line else None)
                    # a half line or frame before the unplug is gone
                    self.model.reader = LineReader()
                    self.model.ubx = UbxReader()
                if self._watcher is not None:
                    self._watcher.drain()
                waiting = port.in_waiting
                if waiting:
                    self.model.feed(port.read(waiting), now)
            except PortError as exc:
                self.link.failed(exc)
        try:
            self.model.update(now)
        except Exception as exc:  # noqa: BLE001 - a fault of the model, logged, never raised
            self.model.fault(exc, "the clock update", now)

    def stamp(self, t_host: float) -> TimeStamp | None:
        return self.model.stamp(t_host)

    @property
    def fix(self) -> bool:
        return self.model.fix

    def close(self) -> None:
        if self._watcher is not None:
            self._watcher.close()
        self.link.close()
