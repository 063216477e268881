"""Real serial ports: :func:`open_serial` (pyserial, lines set before the open), the
:class:`GuardedPort` it returns (every failure of an unplugged device a :data:`PortError`), and
:func:`close_in_state` (closing with the lines left where they must stay)."""

from __future__ import annotations

import contextlib
import logging

import serial

__all__ = ["PortError", "open_serial", "GuardedPort", "close_in_state", "MODEM_LINES",
           "TERMIOS_ERRORS"]

log = logging.getLogger("skyrange.capture.ports")

PortError = serial.SerialException
MODEM_LINES = ("cd", "cts", "dsr", "ri")


def open_serial(url: str, baudrate: int = 9600, timeout: float = 0.0, *,
                lines: dict[str, bool] | None = None):
    """Open a real port (``/dev/ttyUSB0``, ``COM3``, any pyserial URL such as ``loop://``), 8N1,
    with RTS and DTR at ``lines`` (``{"rts": False, "dtr": False}`` by default).

    The port object is made unopened and its lines set before ``open()``: pyserial 3.5 applies
    them as it opens (on Windows in the port's DCB, so the lines never leave that state; on Linux
    and macOS by an ioctl just after the system's ``open()``, which has already raised RTS and
    DTR: a pulse of 1-20 ms that no program can prevent, see the README on wiring).
    """
    lines = {"rts": False, "dtr": False} | dict(lines or {})
    port = serial.serial_for_url(url, do_not_open=True, baudrate=baudrate, bytesize=8,
                                 parity="N", stopbits=1, timeout=timeout, write_timeout=1.0)
    port.rts = bool(lines["rts"])
    port.dtr = bool(lines["dtr"])
    port.open()
    return GuardedPort(port)


try:  # the error a hung-up tty raises from tcflush/tcgetattr (not an OSError)
    import termios as _termios

    TERMIOS_ERRORS: tuple[type[BaseException], ...] = (_termios.error,)
except ImportError:  # pragma: no cover - Windows
    TERMIOS_ERRORS = ()

#: What a real port raises when its device goes away: pyserial's SerialException, a plain
#: OSError (EIO from ``in_waiting`` or setting a line on a hung-up Linux tty) and
#: ``termios.error`` (``reset_input_buffer()``); :class:`GuardedPort` makes each a PortError.
_PORT_FAULTS = (OSError, serial.SerialException) + TERMIOS_ERRORS


def _as_port_error(exc: BaseException) -> PortError:
    if isinstance(exc, PortError):
        return exc
    msg = str(exc) or type(exc).__name__
    if isinstance(exc, OSError) and exc.errno is not None and str(exc.errno) not in msg:
        msg = f"[Errno {exc.errno}] {msg}"
    err = PortError(msg)
    if isinstance(exc, OSError):
        err.errno = exc.errno
    return err


class GuardedPort:
    """A ``serial.Serial`` whose every operation raises only :data:`PortError` when the device
    fails (the message kept), so that a driver's ``except PortError`` catches an unplug."""

    def __init__(self, port):
        object.__setattr__(self, "_port", port)

    def _call(self, fn, *args):
        try:
            return fn(*args)
        except _PORT_FAULTS as exc:
            raise _as_port_error(exc) from exc

    def read(self, size: int = 1) -> bytes:
        return self._call(self._port.read, size)

    def write(self, data) -> int:
        return self._call(self._port.write, data)

    @property
    def in_waiting(self) -> int:
        return self._call(lambda: self._port.in_waiting)

    def reset_input_buffer(self) -> None:
        self._call(self._port.reset_input_buffer)

    def reset_output_buffer(self) -> None:
        self._call(self._port.reset_output_buffer)

    def flush(self) -> None:
        self._call(self._port.flush)

    def fileno(self) -> int:
        return self._call(self._port.fileno)

    def close(self) -> None:
        self._call(self._port.close)

    @property
    def is_open(self) -> bool:
        return bool(self._port.is_open)

    def _get(self, name: str):
        return self._call(getattr, self._port, name)

    def _setter(name):  # noqa: N805 - a helper used in the class body
        def fset(self, value):
            self._call(setattr, self._port, name, value)
        return fset

    rts = property(lambda self: self._get("rts"), _setter("rts"))
    dtr = property(lambda self: self._get("dtr"), _setter("dtr"))
    timeout = property(lambda self: self._get("timeout"), _setter("timeout"))
    cd = property(lambda self: self._get("cd"))
    cts = property(lambda self: self._get("cts"))
    dsr = property(lambda self: self._get("dsr"))
    ri = property(lambda self: self._get("ri"))
    del _setter

    def __getattr__(self, name):  # anything else (port, baudrate, ...): the serial.Serial's
        if name.startswith("__") or name == "_port":
            raise AttributeError(name)
        value = self._call(getattr, self._port, name)
        if callable(value):
            def guarded(*args, **kwargs):
                return self._call(lambda: value(*args, **kwargs))
            return guarded
        return value

    def __setattr__(self, name, value):
        self._call(setattr, self._port, name, value)

    def __repr__(self) -> str:
        return f"GuardedPort({self._port!r})"


def close_in_state(port, lines: dict[str, bool]) -> None:
    """Set RTS/DTR to ``lines`` and close the port so that they stay there where possible.

    A Unix port closes with HUPCL set, which drops (releases) both lines on the last close. When
    a line must stay asserted (a trigger of polarity "clear" is not firing while asserted), HUPCL
    is cleared first (before the lines are set; the port is closed even if setting one fails),
    so the lines keep their state until the adapter is unplugged; when all lines are released
    anyway HUPCL does what is wanted and is left alone.
    """
    try:
        if any(lines.values()):  # first, so that the close keeps the lines even if setting
            _clear_hupcl(port)  # one of them fails below
        for name, level in lines.items():
            setattr(port, name, bool(level))
    finally:
        port.close()


def _clear_hupcl(port) -> None:
    if hasattr(port, "hupcl"):  # the virtual port
        port.hupcl = False
        return
    with contextlib.suppress(ImportError, AttributeError, OSError, ValueError, *TERMIOS_ERRORS):
        import termios

        fd = port.fileno()
        attrs = termios.tcgetattr(fd)
        attrs[2] &= ~termios.HUPCL
        termios.tcsetattr(fd, termios.TCSANOW, attrs)
