"""The simulated DSLR on its remote cable: the shutter opens on the contact (after its lag),
the frame is written into the tether folder after the exposure."""

from __future__ import annotations

import io
from pathlib import Path

import cv2
import numpy as np
from astropy.io import fits

from ..clock import VirtualClock
from ..trigger import TriggerConfig
from .faults import Faults
from .mount import SimMount
from .sky import SimSky

__all__ = ["SimCamera"]


class SimCamera:
    """A DSLR on the remote cable: opens its shutter ``lag_s`` after the contact closes and
    writes each frame into the tether folder ``write_s`` after the exposure.

    ``cable_filter_s`` > 0 is a cable that passes only a closure held that long (an RC delay
    in front of its optocoupler): shorter pulses, such as the 1-20 ms a Unix ``open()`` puts
    on RTS and DTR, never reach the camera, and every closure reaches it that much later.
    ``contacts`` records (true UTC, closed) of every closure the camera sees.
    """

    def __init__(self, clock: VirtualClock, faults: Faults, folder: Path, sky: SimSky | None,
                 mount: SimMount | None, trigger: TriggerConfig, *, exptime_s: float,
                 lag_s: float, write_s: float = 0.8, fmt: str = "jpeg",
                 fallback_pointing: tuple[float, float] = (0.0, 0.0),
                 cable_filter_s: float = 0.0, download_s: float = 0.2):
        self.clock, self.faults, self.folder = clock, faults, Path(folder)
        self.sky, self.mount, self.trigger = sky, mount, trigger
        self.exptime_s, self.lag_s, self.write_s, self.fmt = exptime_s, lag_s, write_s, fmt
        self.fallback = fallback_pointing
        self.cable_filter_s = cable_filter_s
        self.download_s = download_s
        self.active = trigger.polarity == "assert"
        self._line_closed = False
        self._edge = 0  # counts line changes: a filtered closure must still be the same one
        self.contacts: list[tuple[float, bool]] = []
        # a camera's file numbering goes on from what its card (the folder) holds
        numbers = [int(p.stem[4:]) for p in self.folder.glob("IMG_*.*") if p.stem[4:].isdigit()]
        self.count = max(numbers, default=0)
        self._open: float | None = None
        self.exposures: list[dict] = []  # truth: true UTC of shutter open/close, file written

    def on_line(self, name: str, level: bool) -> None:
        if name.upper() != self.trigger.shutter_line:
            return
        closed = level == self.active
        self._edge += 1
        self._line_closed = closed
        if self.cable_filter_s > 0:
            edge = self._edge

            def through():
                if self._edge == edge:  # held through the filter
                    self._contact(closed)
            self.clock.call_later(self.cable_filter_s, through)
            return
        self._contact(closed)

    def _contact(self, closed: bool) -> None:
        now = self.clock.true_time
        self.contacts.append((now, closed))
        if closed and self._open is None:
            self.count += 1
            self._open = now + self.lag_s
            if self.trigger.mode == "pulse":
                n, t_open = self.count, self._open
                self.clock.call_at(t_open + self.exptime_s, lambda: self._end(n, t_open))
        elif not closed and self._open is not None and self.trigger.mode == "bulb":
            n, t_open = self.count, self._open
            self.clock.call_at(now + self.lag_s, lambda: self._end(n, t_open))

    def _end(self, n: int, t_open: float) -> None:
        self._open = None
        t_close = self.clock.true_time
        pointing = self.mount.pointing() if self.mount is not None else self.fallback
        rec = {"n": n, "open_utc": t_open, "close_utc": t_close, "file": None,
               "pointing": pointing}
        self.exposures.append(rec)
        if n in self.faults.missing_frames:
            return
        self.clock.call_later(self.write_s, lambda: self._write(rec))

    def _encode(self, rec: dict) -> list[tuple[str, bytes]]:
        if self.sky is not None:
            img = self.sky.render(rec["open_utc"], rec["close_utc"], *rec["pointing"], rec["n"])
        else:
            img = np.random.default_rng(rec["n"]).poisson(5.0, (48, 64)).astype(np.uint8)
        stem = f"IMG_{rec['n']:04d}"
        raw = b"II*\x00" + bytes(64)  # a stand-in: no RAW encoder here
        if self.fmt in ("jpeg", "jpeg+cr2"):
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_GRAY2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, 95])
            assert ok
            out = [(f"{stem}.JPG", buf.tobytes())]
            return out + ([(f"{stem}.CR2", raw)] if self.fmt == "jpeg+cr2" else [])
        if self.fmt == "fits":
            bio = io.BytesIO()
            fits.PrimaryHDU(img.astype(np.uint16)).writeto(bio)
            return [(f"{stem}.FITS", bio.getvalue())]
        if self.fmt == "cr2":
            return [(f"{stem}.CR2", raw)]
        raise ValueError(f"unknown camera format {self.fmt!r}")

    def _write(self, rec: dict) -> None:
        self.folder.mkdir(parents=True, exist_ok=True)
        files = self._encode(rec)
        rec["file"] = files[0][0]
        for name, data in files:
            half = len(data) // 2
            path = self.folder / name
            path.write_bytes(data[:half])  # the camera is still writing ...

            def rest(path=path, tail=data[half:]):
                with open(path, "ab") as fh:
                    fh.write(tail)
            self.clock.call_later(self.download_s, rest)  # ... and finishes download_s later

