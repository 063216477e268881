"""The Celestron NexStar hand-controller serial protocol (9600 baud, 8N1).

Every command is a few ASCII bytes; every reply ends with ``#``. Positions are fractions of a
revolution as hexadecimal: 16-bit (``E``/``R``) or, as used here, 32-bit "precise" (``e``/``r``:
``"34AB0500,12CE0500#"``). Declination is the same fraction of the signed angle, so -10 deg is
``0x10000_0000 - 10/360 * 2**32``. Commands used:

=========  ==========================  ================================================
``Kx``     echo                        ``x#``
``V``      hand-controller version     two bytes (major, minor) ``#``
``e``      get precise RA/Dec          ``RRRRRRRR,DDDDDDDD#``
``r...``   goto precise RA/Dec         ``#``
``L``      goto in progress            ``0#`` / ``1#``
``M``      cancel goto                 ``#``
``J``      alignment complete          byte 0/1 ``#``
``t``      get tracking mode           byte mode ``#``
``T`` m    set tracking mode           ``#``
=========  ==========================  ================================================

Tracking modes: 0 off, 1 alt-az, 2 EQ north, 3 EQ south. The encoder/decoder functions are
pure; :class:`NexStar` adds timeouts (a reply must end within ``timeout_s``) and retries
(the input is flushed and the command sent again).
"""

from __future__ import annotations

from dataclasses import dataclass

from .clock import Clock
from .ports import PortError

__all__ = ["MountError", "MountTimeout", "TRACKING_MODES", "encode_fraction", "decode_fraction",
           "encode_goto_precise", "decode_radec_precise", "NexStar", "MountConfig"]

TRACKING_MODES = {0: "off", 1: "alt-az", 2: "eq-north", 3: "eq-south"}
_REV = 1 << 32


class MountError(OSError):
    """The mount answered something that is not a valid reply."""


class MountTimeout(MountError):
    """The mount did not answer (after the retries)."""


@dataclass(frozen=True)
class MountConfig:
    timeout_s: float = 2.0  # a reply must be complete within this
    retries: int = 2  # extra attempts after a timeout or a malformed reply
    settle_s: float = 2.0  # after a goto ends, before the first frame
    goto_timeout_s: float = 180.0  # a goto that takes longer is cancelled
    tolerance_deg: float = 0.5  # a position further than this from the target: goto failed
    epoch: str = "j2000"  # coordinates the hand controller takes: "j2000" or "jnow"

    def __post_init__(self):
        if self.epoch not in ("j2000", "jnow"):
            raise ValueError(f"mount epoch must be 'j2000' or 'jnow', got {self.epoch!r}")


def encode_fraction(angle_deg: float, bits: int = 32) -> str:
    """An angle as the hex fraction of a revolution (negative angles wrap)."""
    n = 1 << bits
    value = int(round((angle_deg % 360.0) / 360.0 * n)) % n
    return f"{value:0{bits // 4}X}"


def decode_fraction(text: str) -> float:
    """A hex fraction of a revolution (16 or 32 bits) as degrees in [0, 360)."""
    if len(text) not in (4, 8) or any(c not in "0123456789ABCDEFabcdef" for c in text):
        raise MountError(f"not a 4- or 8-digit hex fraction: {text!r}")
    return int(text, 16) / (1 << (4 * len(text))) * 360.0


def encode_goto_precise(ra_deg: float, dec_deg: float) -> bytes:
    """The ``r`` command for (RA, Dec) in degrees."""
    if not -90.0 <= dec_deg <= 90.0:
        raise ValueError(f"declination {dec_deg} outside [-90, 90]")
    return f"r{encode_fraction(ra_deg)},{encode_fraction(dec_deg)}".encode("ascii")


def decode_radec_precise(reply: bytes) -> tuple[float, float]:
    """The reply of ``e`` (without ``#``) as (RA in [0, 360), Dec in [-90, 90]) degrees."""
    try:
        text = reply.decode("ascii")
    except UnicodeDecodeError:
        raise MountError(f"RA/Dec reply is not ASCII: {reply!r}") from None
    ra_s, sep, dec_s = text.partition(",")
    if not sep:
        raise MountError(f"RA/Dec reply has no comma: {text!r}")
    ra, dec = decode_fraction(ra_s), decode_fraction(dec_s)
    if dec > 180.0:
        dec -= 360.0
    if not -90.0 - 1e-6 <= dec <= 90.0 + 1e-6:
        raise MountError(f"declination {dec:.4f} out of range in {text!r}")
    return ra, dec


class NexStar:
    """A NexStar hand controller on ``port`` (non-blocking reads; waits through ``clock``)."""

    def __init__(self, port, clock: Clock, config: MountConfig | None = None):
        self.port = port
        self.clock = clock
        self.config = config or MountConfig()

    def command(self, cmd: bytes, reply_len: int | None = None) -> bytes:
        """Send ``cmd``; return the reply without its ``#``. ``reply_len`` (with the ``#``) for
        binary replies, which may contain a ``#`` byte."""
        last: MountError | None = None
        for attempt in range(self.config.retries + 1):
            if attempt:
                self.port.reset_input_buffer()
            self.port.write(cmd)
            try:
                return self._reply(reply_len)
            except MountError as exc:
                last = exc
        assert last is not None
        if isinstance(last, MountTimeout):
            raise MountTimeout(f"mount: no reply to {cmd[:1]!r} after "
                               f"{self.config.retries + 1} attempts of "
                               f"{self.config.timeout_s:g} s") from None
        raise last

    def _reply(self, reply_len: int | None) -> bytes:
        deadline = self.clock.now() + self.config.timeout_s
        buf = bytearray()
        while True:
            waiting = self.port.in_waiting
            if waiting:
                buf += self.port.read(waiting)
                if reply_len is not None and len(buf) >= reply_len:
                    if buf[reply_len - 1:reply_len] != b"#":
                        raise MountError(f"mount: reply {bytes(buf)!r} does not end with '#'")
                    return bytes(buf[:reply_len - 1])
                if reply_len is None and b"#" in buf:
                    return bytes(buf[:buf.index(b"#")])
            if self.clock.now() >= deadline:
                raise MountTimeout(f"mount: no complete reply within {self.config.timeout_s:g} s"
                                   + (f" (got {bytes(buf)!r})" if buf else ""))
            self.clock.sleep(0.002)

    # -- the commands ---------------------------------------------------------------------------
    def echo(self, char: str = "x") -> bool:
        return self.command(b"K" + char.encode("ascii")) == char.encode("ascii")

    def version(self) -> tuple[int, int]:
        r = self.command(b"V", reply_len=3)
        return r[0], r[1]

    def get_radec(self) -> tuple[float, float]:
        return decode_radec_precise(self.command(b"e"))

    def goto_radec(self, ra_deg: float, dec_deg: float) -> None:
        reply = self.command(encode_goto_precise(ra_deg, dec_deg))
        if reply:
            raise MountError(f"mount: unexpected reply to goto: {reply!r}")

    def goto_in_progress(self) -> bool:
        r = self.command(b"L")
        if r not in (b"0", b"1"):
            raise MountError(f"mount: goto-in-progress reply must be '0' or '1', got {r!r}")
        return r == b"1"

    def cancel_goto(self) -> None:
        self.command(b"M")

    def alignment_complete(self) -> bool:
        r = self.command(b"J", reply_len=2)
        return r[0] == 1

    def tracking_mode(self) -> int:
        r = self.command(b"t", reply_len=2)
        if r[0] not in TRACKING_MODES:
            raise MountError(f"mount: unknown tracking mode {r[0]}")
        return r[0]

    def set_tracking_mode(self, mode: int) -> None:
        if mode not in TRACKING_MODES:
            raise ValueError(f"tracking mode must be one of {TRACKING_MODES}, got {mode}")
        self.command(b"T" + bytes([mode]))


def is_port_error(exc: BaseException) -> bool:
    """A transport failure (unplugged), as opposed to a mount that is silent or confused."""
    return isinstance(exc, PortError) and not isinstance(exc, MountError)
