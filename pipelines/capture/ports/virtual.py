"""The in-memory serial port of the simulated rig (:class:`VirtualPort`, over a virtual clock)
and the bus its devices are plugged into and unplugged from (:class:`VirtualBus`)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..clock import VirtualClock
from .serial_port import MODEM_LINES, PortError

__all__ = ["VirtualPort", "VirtualBus"]


class VirtualPort:
    """The host end of an in-memory serial cable to a simulated device.

    The device pushes bytes with :meth:`feed` and drives its lines with :meth:`set_line`;
    what the host writes goes to ``device.on_bytes(data)``, and host line changes reach
    ``device.on_line(name, level)`` after a USB latency drawn in ``latency_s`` (the adapter's
    delay: what separates the command from the physical edge).

    ``lines`` are RTS/DTR as set before opening; ``open_pulse_s`` > 0 is a Unix open: both lines
    asserted for that long before they take those levels. ``line_log`` records (host time, line,
    level) of every host line as the device sees it, from the moment of opening. Closing with
    ``hupcl`` (the Unix default) releases both lines.
    """

    def __init__(self, clock: VirtualClock, device=None, *, name: str = "virtual",
                 latency_s: tuple[float, float] = (0.0, 0.0), seed: int = 0,
                 timeout: float | None = 0.0, lines: dict[str, bool] | None = None,
                 open_pulse_s: float = 0.0):
        self.clock = clock
        self.device = device
        self.name = name
        self.latency_s = latency_s
        self.timeout = timeout
        self._rng = np.random.default_rng(seed)
        self._rx = bytearray()
        self._lines = {"rts": False, "dtr": False, "cd": False, "cts": False, "dsr": False,
                       "ri": False}
        self._listeners: list[Callable[[str, bool], None]] = []
        self.is_open = True
        self.unplugged = False
        self.hupcl = True
        self.line_log: list[tuple[float, str, bool]] = []
        want = {"rts": False, "dtr": False} | dict(lines or {})
        if open_pulse_s > 0:  # the system raises both lines before the program can set them
            for line in ("rts", "dtr"):
                self._set_host_line(line, True)
            self.clock.call_later(open_pulse_s, lambda: self._settle(want))
        else:
            for line in ("rts", "dtr"):
                self.line_log.append((self.clock.now(), line, False))
            self._settle(want)

    def _settle(self, want: dict[str, bool]) -> None:
        if self.is_open and not self.unplugged:
            for line, level in want.items():
                self._set_host_line(line, level)

    # -- host side ----------------------------------------------------------------------------
    def _check(self) -> None:
        if self.unplugged:
            raise PortError(f"{self.name}: device disconnected")
        if not self.is_open:
            raise PortError(f"{self.name}: port not open")

    def read(self, size: int = 1) -> bytes:
        self._check()
        if not self._rx and self.timeout:
            self.clock.wait(lambda: bool(self._rx) or self.unplugged, self.timeout)
            self._check()
        out = bytes(self._rx[:size])
        del self._rx[:size]
        return out

    def write(self, data: bytes) -> int:
        self._check()
        data = bytes(data)
        if self.device is not None and hasattr(self.device, "on_bytes"):
            self.device.on_bytes(data)
        return len(data)

    @property
    def in_waiting(self) -> int:
        self._check()
        return len(self._rx)

    def reset_input_buffer(self) -> None:
        self._check()
        self._rx.clear()

    def flush(self) -> None:
        self._check()

    def close(self) -> None:
        if self.is_open and not self.unplugged and self.hupcl:
            for line in ("rts", "dtr"):
                self._set_host_line(line, False)
        self.is_open = False

    def _latency(self) -> float:
        lo, hi = self.latency_s
        return float(self._rng.uniform(lo, hi)) if hi > 0 else 0.0

    def _set_host_line(self, name: str, level: bool) -> None:
        self._check()
        level = bool(level)
        if self._lines[name] == level:
            return
        self._lines[name] = level
        self.line_log.append((self.clock.now(), name, level))
        if self.device is not None and hasattr(self.device, "on_line"):
            delay = self._latency()
            dev = self.device
            if delay > 0:
                self.clock.call_later(delay, lambda: dev.on_line(name, level))
            else:
                dev.on_line(name, level)

    rts = property(lambda self: self._lines["rts"],
                   lambda self, v: self._set_host_line("rts", v))
    dtr = property(lambda self: self._lines["dtr"],
                   lambda self, v: self._set_host_line("dtr", v))

    def _get_line(self, name: str) -> bool:
        self._check()
        return self._lines[name]

    cd = property(lambda self: self._get_line("cd"))
    cts = property(lambda self: self._get_line("cts"))
    dsr = property(lambda self: self._get_line("dsr"))
    ri = property(lambda self: self._get_line("ri"))

    def add_line_listener(self, fn: Callable[[str, bool], None]) -> None:
        """Call ``fn(line, level)`` on every device line change, after the port's latency
        (the virtual equivalent of a thread blocked in TIOCMIWAIT)."""
        self._listeners.append(fn)

    # -- device side --------------------------------------------------------------------------
    def feed(self, data: bytes) -> None:
        if self.is_open and not self.unplugged:
            self._rx += data

    def set_line(self, name: str, level: bool) -> None:
        if name not in MODEM_LINES:
            raise ValueError(f"a device drives {MODEM_LINES}, not {name!r}")
        level = bool(level)
        if self._lines[name] == level:
            return
        self._lines[name] = level
        if self.unplugged or not self.is_open:
            return
        for fn in list(self._listeners):
            delay = self._latency()
            if delay > 0:
                self.clock.call_later(delay, lambda fn=fn: fn(name, level))
            else:
                fn(name, level)


class VirtualBus:
    """Named virtual devices the simulated rig plugs in; :meth:`open` is the port factory.

    ``unplug(name)`` makes the open port fail and refuses reopening until ``plug(name)``.
    """

    def __init__(self, clock: VirtualClock):
        self.clock = clock
        self.devices: dict[str, object] = {}
        self.ports: dict[str, VirtualPort] = {}
        self.unplugged: set[str] = set()
        self.opens: dict[str, int] = {}
        self._latency: dict[str, tuple[tuple[float, float], int]] = {}
        self._pulse: dict[str, float] = {}

    def attach(self, name: str, device, *, latency_s=(0.0, 0.0), seed: int = 0,
               open_pulse_s: float = 0.0) -> None:
        """Plug ``device`` in as ``name``; ``open_pulse_s`` > 0: its port opens as on Linux
        and macOS, RTS and DTR asserted that long before they take their set levels."""
        self.devices[name] = device
        self._latency[name] = (latency_s, seed)
        self._pulse[name] = open_pulse_s

    def open(self, name: str, baudrate: int = 9600, timeout: float = 0.0, *,
             lines: dict[str, bool] | None = None) -> VirtualPort:
        if name not in self.devices:
            raise PortError(f"could not open port {name}: no such device")
        if name in self.unplugged:
            raise PortError(f"could not open port {name}: device not present")
        self.opens[name] = self.opens.get(name, 0) + 1
        latency, seed = self._latency[name]
        port = VirtualPort(self.clock, self.devices[name], name=name, latency_s=latency,
                           seed=seed + 1000 * self.opens[name], timeout=timeout, lines=lines,
                           open_pulse_s=self._pulse.get(name, 0.0))
        old = self.ports.get(name)
        if old is not None:
            old.close()
        self.ports[name] = port
        dev = self.devices[name]
        if hasattr(dev, "connect"):
            dev.connect(port)
        return port

    def unplug(self, name: str) -> None:
        self.unplugged.add(name)
        if name in self.ports:
            self.ports[name].unplugged = True

    def plug(self, name: str) -> None:
        self.unplugged.discard(name)

