"""The faults a simulated rig injects: windows of true UTC, parsed from their text form."""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["Faults"]


@dataclass
class Faults:
    """Fault windows in true UTC (POSIX seconds): (start, end)."""

    nmea_garbage: list[tuple[float, float]] = field(default_factory=list)
    gps_loss: list[tuple[float, float]] = field(default_factory=list)  # no fix, no PPS
    pps_loss: list[tuple[float, float]] = field(default_factory=list)  # NMEA fine, no PPS
    mount_silent: list[tuple[float, float]] = field(default_factory=list)
    unplug: list[tuple[str, float, float]] = field(default_factory=list)  # device, start, end
    disk_full: list[tuple[float, float]] = field(default_factory=list)
    missing_frames: set[int] = field(default_factory=set)  # camera trigger numbers (1-based)

    @staticmethod
    def within(windows, t: float) -> bool:
        return any(a <= t < b for a, b in windows)

    @classmethod
    def parse(cls, spec: str, t0: float) -> Faults:
        """``kind@start+duration`` items, comma-separated, seconds from ``t0``; ``missing@N``
        drops the Nth frame; ``unplug-DEVICE@start+duration``. Example:
        ``gps_loss@60+40,nmea_garbage@10+20,missing@3,unplug-gps@100+15,disk_full@300+999``."""
        f = cls()
        for item in filter(None, (s.strip() for s in spec.split(","))):
            kind, _, when = item.partition("@")
            if kind == "missing":
                f.missing_frames.add(int(when))
                continue
            start, _, dur = when.partition("+")
            a = t0 + float(start)
            b = a + float(dur or 1e9)
            if kind.startswith("unplug-"):
                f.unplug.append((kind[len("unplug-"):], a, b))
            elif kind in ("nmea_garbage", "gps_loss", "pps_loss", "mount_silent", "disk_full"):
                getattr(f, kind).append((a, b))
            else:
                raise ValueError(f"unknown fault {kind!r} in {spec!r}")
        return f

