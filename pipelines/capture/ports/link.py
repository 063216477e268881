"""A device's port kept open: reopened with exponential backoff after the device goes away,
each loss and return reported as a :class:`LinkEvent`."""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass

from ..clock import Clock
from .serial_port import TERMIOS_ERRORS

__all__ = ["LinkEvent", "Link"]


@dataclass
class LinkEvent:
    kind: str  # "device_lost" or "device_back"
    device: str
    detail: str


class Link:
    """One device's port, reopened with exponential backoff after the device goes away.

    ``port()`` returns the open port, or None while the device is away (and tries to reopen it
    when the backoff allows). A driver that gets a ``PortError`` calls :meth:`failed`.
    State changes are reported to ``on_event(LinkEvent)`` for the capture log. ``closer(port)``
    closes the port (plain ``close()`` by default; the trigger's leaves its lines not firing,
    :func:`close_in_state`, which a plain close on a Unix port does not with polarity "clear").
    """

    def __init__(self, device: str, opener: Callable[[], object], clock: Clock, *,
                 backoff_s: tuple[float, float] = (1.0, 30.0),
                 on_event: Callable[[LinkEvent], None] | None = None,
                 closer: Callable[[object], None] | None = None):
        self.device = device
        self.opener = opener
        self.closer = closer or (lambda port: port.close())
        self.clock = clock
        self.backoff_min, self.backoff_max = backoff_s
        self.on_event = on_event or (lambda e: None)
        self._port = None
        self._next_try = -float("inf")
        self._delay = self.backoff_min
        self.lost = False
        self.generation = 0  # increments on every (re)open: drivers reset their state
        self.attempts = 0

    def port(self):
        if self._port is not None:
            return self._port
        if self.clock.now() < self._next_try:
            return None
        self.attempts += 1
        try:
            self._port = self.opener()
        except (OSError, ValueError) as exc:
            self._schedule_retry()
            if not self.lost:
                self.lost = True
                self.on_event(LinkEvent("device_lost", self.device, f"cannot open: {exc}"))
            return None
        self.generation += 1
        self._delay = self.backoff_min
        if self.lost:
            self.lost = False
            self.on_event(LinkEvent("device_back", self.device,
                                    f"reopened after {self.attempts} attempts"))
        self.attempts = 0
        return self._port

    @property
    def current(self):
        """The port if it is open now (never tries to open it), else None."""
        return self._port

    def failed(self, exc: BaseException) -> None:
        """The port raised: close it and retry later."""
        self._close_port()
        if not self.lost:
            self.lost = True
            self.on_event(LinkEvent("device_lost", self.device, str(exc)))
            self._next_try = -float("inf")  # the first reopen is at once (a glitch, maybe)
            self._delay = self.backoff_min
        else:
            self._schedule_retry()

    def _close_port(self) -> None:
        if self._port is not None:
            port, self._port = self._port, None
            try:
                self.closer(port)
            except (OSError, ValueError, *TERMIOS_ERRORS):
                # the closer could not finish (a line did not take): the port is closed anyway
                with contextlib.suppress(OSError, ValueError, *TERMIOS_ERRORS):
                    port.close()

    def _schedule_retry(self) -> None:
        self._next_try = self.clock.now() + self._delay
        self._delay = min(self._delay * 2, self.backoff_max)

    def close(self) -> None:
        self._close_port()
