"""The simulated NexStar hand controller and its mount: the commands of its firmware, gotos at
a slew rate, a silent spell on demand."""

from __future__ import annotations

import math

import numpy as np

from ..clock import VirtualClock
from ..nexstar import (
    Firmware,
    decode_fraction,
    encode_fraction,
    from_mount_coords,
    to_mount_coords,
    tracking_codes,
)
from .faults import Faults

__all__ = ["HAND_CONTROLLERS", "SimMount"]


HAND_CONTROLLERS = {"1.2": ((1, 2), None), "1.6": ((1, 6), None), "2.2": ((2, 2), 1),
                    "4.21": ((4, 21), 11), "cge-3.02": ((3, 2), 5)}


class SimMount:
    """A NexStar hand controller (``firmware``, a key of :data:`HAND_CONTROLLERS`) on an
    equatorial mount that slews at ``slew_deg_s``. It answers only the commands its firmware
    has (an unknown one gets no answer, as on the real one) and takes and reports coordinates
    of ``epoch`` (JNow, as Celestron's do); :meth:`pointing` is where the camera looks, ICRS."""

    def __init__(self, clock: VirtualClock, faults: Faults, *, slew_deg_s: float = 4.0,
                 pointing_error_deg: float = 0.02, reply_s: float = 0.03, seed: int = 0,
                 firmware: str = "4.21", epoch: str = "jnow"):
        if firmware not in HAND_CONTROLLERS:
            raise ValueError(f"simulated hand controller must be one of "
                             f"{sorted(HAND_CONTROLLERS)}, got {firmware!r}")
        self.clock, self.faults = clock, faults
        self.slew_deg_s, self.err, self.reply_s = slew_deg_s, pointing_error_deg, reply_s
        self.firmware, (self.version, self.model) = firmware, HAND_CONTROLLERS[firmware]
        self.epoch = epoch
        self.rng = np.random.default_rng(seed)
        self.port = None
        self._buf = bytearray()
        self.ra, self.dec = 0.0, 90.0  # parked at the pole (mount coordinates)
        self.slew_end = -math.inf
        self.target = self._from = (self.ra, self.dec)
        self.tracking_code = 0  # as on the wire, in this model's numbering
        self.aligned = True
        self.commands: list[bytes] = []
        self._sky: tuple[tuple[float, float], tuple[float, float]] | None = None

    @property
    def tracking(self) -> str | None:
        """The tracking mode's name (this model's numbering decoded)."""
        return tracking_codes(Firmware(self.version, self.model)).get(self.tracking_code)

    def point_at_sky(self, ra_deg: float, dec_deg: float) -> None:
        """Put the mount where it looks at ICRS (RA, Dec) now (not parked)."""
        self.ra, self.dec = to_mount_coords(ra_deg, dec_deg, self.clock.true_time, self.epoch)
        self.target = self._from = (self.ra, self.dec)

    def connect(self, port) -> None:
        self.port = port
        self._buf.clear()

    def _to_sky(self, radec: tuple[float, float]) -> tuple[float, float]:
        if self._sky is None or self._sky[0] != radec:
            self._sky = (radec, from_mount_coords(*radec, self.clock.true_time, self.epoch))
        return self._sky[1]

    def pointing(self) -> tuple[float, float]:
        """ICRS (RA, Dec) the optical axis points at (the target while slewing)."""
        mount = (self.ra, self.dec) if self.clock.true_time >= self.slew_end else self.target
        return self._to_sky(mount)

    def _has(self, version: tuple[int, int]) -> bool:
        return self.version >= version

    def on_bytes(self, data: bytes) -> None:
        if Faults.within(self.faults.mount_silent, self.clock.true_time):
            return
        self._buf += data
        lengths = {b"K": 2, b"T": 2, b"r": 18, b"R": 10}
        while self._buf:
            n = lengths.get(bytes(self._buf[:1]), 1)
            if len(self._buf) < n:
                return
            cmd, self._buf = bytes(self._buf[:n]), self._buf[n:]
            self.commands.append(cmd)
            reply = self._answer(cmd)
            if reply is not None:
                self.clock.call_later(self.reply_s, lambda r=reply, p=self.port: p.feed(r))

    def _goto(self, ra: float, dec: float) -> None:
        dec = dec - 360.0 if dec > 180 else dec
        dist = math.hypot((ra - self.ra + 180) % 360 - 180, dec - self.dec)
        self.slew_end = self.clock.true_time + 2.0 + dist / self.slew_deg_s
        self.target = (ra, dec)
        self._from = (self.ra, self.dec)
        e = self.rng.normal(0, self.err, 2)
        self.ra = (ra + e[0] / max(math.cos(math.radians(dec)), 0.1)) % 360
        self.dec = float(np.clip(dec + e[1], -90, 90))

    def _answer(self, cmd: bytes) -> bytes | None:
        c = cmd[:1]
        slewing = self.clock.true_time < self.slew_end
        precise = self._has((2, 2))
        if c == b"K":
            return cmd[1:2] + b"#"
        if c == b"V" and self._has((1, 6)):
            return bytes(self.version) + b"#"
        if c == b"m" and self._has((2, 2)):
            return bytes([self.model or 0]) + b"#"
        if c in (b"e", b"E") and (c == b"E" or precise):
            ra, dec = self._from if slewing else (self.ra, self.dec)
            bits = 32 if c == b"e" else 16
            return f"{encode_fraction(ra, bits)},{encode_fraction(dec, bits)}#".encode()
        if c in (b"r", b"R") and (c == b"R" or precise):
            text = cmd[1:].decode("ascii", "replace")
            k = 8 if c == b"r" else 4
            try:
                ra, dec = decode_fraction(text[:k]), decode_fraction(text[k + 1:2 * k + 1])
            except OSError:  # MountError: garbled, the hand controller ignores it
                return None
            self._goto(ra, dec)
            return b"#"
        if c == b"L":
            return b"1#" if slewing else b"0#"
        if c == b"M":
            self.slew_end = self.clock.true_time
            return b"#"
        if c == b"J":
            return bytes([1 if self.aligned else 0]) + b"#"
        if c == b"t" and self._has((2, 3)):
            return bytes([self.tracking_code]) + b"#"
        if c == b"T" and self._has((1, 6)):
            self.tracking_code = cmd[1]
            return b"#"
        return None  # unknown to this firmware: the hand controller says nothing

