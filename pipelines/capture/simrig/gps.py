"""The simulated GPS receivers: NMEA, UBX or both, once a second after the PPS edge, with
garbage and losses on demand."""

from __future__ import annotations

import math
import struct

import numpy as np
from astropy.time import Time

from ..clock import VirtualClock
from ..nmea import sentence
from ..ubx import NAV_PVT, NAV_TIMEUTC, frame
from .faults import Faults

__all__ = ["GPS_RECEIVERS", "SimGps"]


def _nmea_coord(value: float, lat: bool) -> tuple[str, str]:
    hemi = ("N" if value >= 0 else "S") if lat else ("E" if value >= 0 else "W")
    v = abs(value)
    deg = int(v)
    minutes = (v - deg) * 60
    return (f"{deg:02d}{minutes:07.4f}" if lat else f"{deg:03d}{minutes:07.4f}"), hemi


#: Simulated GPS receivers: what each sends once a second after its PPS edge.
GPS_RECEIVERS = {
    "nmea": "RMC, GGA and ZDA labelled at the whole second",
    "ubx+nmea": "u-blox: binary UBX frames (NAV-PVT, NAV-TIMEUTC, HNR-PVT, ESF-MEAS) "
                "interleaved with RMC, GGA and ZDA",
    "ubx": "u-blox NEO-M8L: time and fix only in UBX (NAV-PVT, HNR-PVT, ESF-MEAS), the NMEA "
           "only GNTXT",
    "fractional": "SiRF/MTK/Telit/Quectel style: RMC, GGA and ZDA labelled at a fixed "
                  "fraction of the second (label_fraction_s, .41-.997)",
}


class SimGps:
    """A GPS receiver (``receiver``, a key of :data:`GPS_RECEIVERS`) sending its messages
    every second after its PPS edge; a fractional-second receiver computes its fix
    ``label_fraction_s`` after the edge and labels it so."""

    def __init__(self, clock: VirtualClock, faults: Faults, lat: float, lon: float,
                 height_m: float, *, pps_line: str | None = "cd", pps_active: bool = True,
                 talker: str = "GN", delay_s: tuple[float, float] = (0.15, 0.45),
                 seed: int = 0, receiver: str = "nmea", label_fraction_s: float = 0.408):
        if receiver not in GPS_RECEIVERS:
            raise ValueError(f"simulated GPS receiver must be one of {sorted(GPS_RECEIVERS)}, "
                             f"got {receiver!r}")
        if not 0.0 <= label_fraction_s < 1.0:
            raise ValueError(f"label_fraction_s must be in [0, 1), got {label_fraction_s}")
        self.clock, self.faults = clock, faults
        self.lat, self.lon, self.height = lat, lon, height_m
        self.pps_line, self.pps_active = pps_line, pps_active
        self.talker, self.delay_s = talker, delay_s
        self.receiver = receiver
        self.fraction = label_fraction_s if receiver == "fractional" else 0.0
        self.rng = np.random.default_rng(seed)
        self.port = None
        self.edges: list[float] = []  # true UTC of every PPS edge sent

    def connect(self, port) -> None:
        self.port = port
        if self.pps_line:
            port.set_line(self.pps_line, not self.pps_active)

    def start(self) -> None:
        self.clock.call_at(math.floor(self.clock.true_time) + 1.0, self._tick)

    def _tick(self) -> None:
        t = round(self.clock.true_time)
        lost = Faults.within(self.faults.gps_loss, t)
        if self.pps_line and self.port is not None and not lost \
                and not Faults.within(self.faults.pps_loss, t):
            self.port.set_line(self.pps_line, self.pps_active)
            self.edges.append(t)
            port = self.port
            self.clock.call_later(0.1, lambda: port.set_line(self.pps_line, not self.pps_active))
        delay = float(self.rng.uniform(*self.delay_s)) + self.fraction
        self.clock.call_at(t + delay, lambda: self._emit(t, lost))
        self.clock.call_at(t + 1.0, self._tick)

    def sentences(self, t: float, lost: bool) -> bytes:
        """What the receiver sends for the fix of second ``t`` (true UTC of its PPS edge)."""
        if self.receiver == "ubx":
            return (self._ubx_pvt(t, lost) + frame(0x28, 0x00, bytes(72))
                    + sentence("GNTXT,01,01,02,ANTSTATUS=OK") + frame(0x10, 0x02, bytes(16)))
        nmea = self._nmea(t, lost)
        if self.receiver == "ubx+nmea":
            k = nmea.index(b"$", 1)  # after the first sentence
            return (self._ubx_pvt(t, lost) + nmea[:k] + frame(0x28, 0x00, bytes(72))
                    + nmea[k:] + self._ubx_timeutc(t, lost) + frame(0x10, 0x02, bytes(16)))
        return nmea

    def _nmea(self, t: float, lost: bool) -> bytes:
        tm = Time(t, format="unix", scale="utc").datetime
        hms = f"{tm:%H%M%S}.{min(round(self.fraction * 1000), 999):03d}" if self.fraction else \
            f"{tm:%H%M%S}.00"
        ddmmyy = f"{tm:%d%m%y}"
        tk = self.talker
        if lost:
            return (sentence(f"{tk}RMC,{hms},V,,,,,,,{ddmmyy},,,N")
                    + sentence(f"{tk}GGA,{hms},,,,,0,00,99.9,,M,,M,,")
                    + sentence(f"{tk}ZDA,{hms},{tm:%d},{tm:%m},{tm:%Y},00,00"))
        la, ns = _nmea_coord(self.lat, True)
        lo, ew = _nmea_coord(self.lon, False)
        sep = 40.0
        return (sentence(f"{tk}RMC,{hms},A,{la},{ns},{lo},{ew},0.01,0.0,{ddmmyy},,,A")
                + sentence(f"{tk}GGA,{hms},{la},{ns},{lo},{ew},1,09,0.9,"
                           f"{self.height - sep:.1f},M,{sep:.1f},M,,")
                + sentence(f"{tk}ZDA,{hms},{tm:%d},{tm:%m},{tm:%Y},00,00"))

    def _utc_fields(self, t: float) -> tuple:
        tm = Time(t, format="unix", scale="utc").datetime
        # the navigation epoch sits by the receiver's clock bias off the second (as the M8L's)
        nano = -420_000 - int(self.rng.integers(0, 5000))
        return tm, nano

    def _ubx_pvt(self, t: float, lost: bool) -> bytes:
        tm, nano = self._utc_fields(t)
        # lost: the receiver's own clock, no fix (validTime set but not fully resolved)
        valid, fix_type, flags, nsv = (0x03, 0, 0x00, 0) if lost else (0x37, 3, 0x01, 9)
        p = struct.pack("<IHBBBBBBIiBBBBiiii", int(t % 604800) * 1000, tm.year, tm.month,
                        tm.day, tm.hour, tm.minute, tm.second, valid, 30, nano, fix_type,
                        flags, 0xE0, nsv, round(self.lon * 1e7), round(self.lat * 1e7),
                        round(self.height * 1000), round((self.height - 40.0) * 1000))
        return frame(*NAV_PVT, p + bytes(92 - len(p)))

    def _ubx_timeutc(self, t: float, lost: bool) -> bytes:
        tm, nano = self._utc_fields(t)
        return frame(*NAV_TIMEUTC, struct.pack(
            "<IIiHBBBBBB", int(t % 604800) * 1000, 30, nano, tm.year, tm.month, tm.day,
            tm.hour, tm.minute, tm.second, 0x03 if lost else 0x07))

    def _emit(self, t: float, lost: bool) -> None:
        data = self.sentences(t, lost)
        if Faults.within(self.faults.nmea_garbage, t) and self.rng.random() < 0.4:
            data = self._corrupt(data)
        if self.port is None:
            return
        # 9600 baud: about 1 ms a character; deliver in a few chunks, cutting lines
        cuts = sorted(self.rng.integers(1, len(data), 3))
        pieces = np.split(np.frombuffer(data, np.uint8), cuts)
        port = self.port
        for k, piece in enumerate(pieces):
            at = int(sum(len(p) for p in pieces[:k + 1])) * 0.00104
            chunk = piece.tobytes()
            self.clock.call_later(at, lambda b=chunk: port.feed(b))

    def _corrupt(self, data: bytes) -> bytes:
        if b"\xb5\x62" in data:  # a UBX frame with a byte hit: its checksum fails
            buf = bytearray(data)
            k = data.index(b"\xb5\x62") + 6
            buf[k] ^= 0x5A
            data = bytes(buf)
        lines = data.split(b"\r\n")[:-1]
        out = bytes(self.rng.integers(0, 256, 7, dtype=np.uint8))  # line noise
        cut, bad = (list(self.rng.permutation(len(lines))) + [-1, -1])[:2]
        for i, line in enumerate(lines):
            if i == cut:
                out += line[: len(line) // 2]  # cut: no end of line, next '$' resyncs
            elif i == bad:
                out += line[:-2] + (b"00" if line[-2:] != b"00" else b"11") + b"\r\n"
            else:
                out += line + b"\r\n"
        return out


#: Simulated hand-controller families: name -> (version, model number or None). 1.2 does not
#: answer ``V``; before 2.2 there are no precise positions and no ``m``; before 2.3 the
