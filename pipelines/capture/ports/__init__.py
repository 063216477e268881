"""Serial ports: the small interface the drivers use, pyserial for real devices, an in-memory
port for the simulated rig, and reconnection with backoff.

The drivers need only: ``read(n)`` (honouring ``timeout``), ``write(b)``, ``in_waiting``,
``reset_input_buffer()``, the host-driven lines ``rts``/``dtr``, the device-driven lines
``cd``/``cts``/``dsr``/``ri``, ``close()`` and ``is_open``. A ``serial.Serial`` has all of these;
:class:`VirtualPort` implements them over a :class:`~pipelines.capture.clock.VirtualClock`.
An unplugged device raises ``PortError`` (``serial.SerialException``, an ``OSError``): the port
:func:`open_serial` returns (a :class:`GuardedPort`) converts what pyserial lets through from a
hung-up tty (a plain ``OSError``, ``termios.error``) into it.
"""

from .link import Link, LinkEvent
from .serial_port import (
    MODEM_LINES,
    TERMIOS_ERRORS,
    GuardedPort,
    PortError,
    close_in_state,
    open_serial,
)
from .virtual import VirtualBus, VirtualPort

__all__ = ["PortError", "open_serial", "GuardedPort", "close_in_state", "VirtualPort",
           "VirtualBus", "Link", "LinkEvent", "MODEM_LINES", "TERMIOS_ERRORS"]
