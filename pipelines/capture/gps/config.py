"""What the GPS time source is configured with (:class:`GpsConfig`) and what it gives: the
UTC of a host instant (:class:`TimeStamp`) and the changes of its state (:class:`GpsEvent`)."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["GpsConfig", "TimeStamp", "GpsEvent"]


@dataclass(frozen=True)
class GpsConfig:
    pps_line: str | None = "DCD"  # "DCD", "CTS" or None (no PPS wired)
    pps_polarity: str = "assert"  # the on-time edge: "assert" (line goes active) or "clear"
    pps_unc_s: float = 0.001  # host stamping of a PPS edge (USB latency, scheduling)
    nmea_latency_s: float = 0.3  # typical delay of the first sentence after its edge
    nmea_unc_s: float = 0.35  # NMEA-only time uncertainty
    nmea_max_delay_s: float = 0.98  # a sentence later than this after an edge is not its label
    pps_timeout_s: float = 1.6  # no edge for this long: PPS lost
    pps_label_timeout_s: float = 10.0  # edges without a readable label this long: PPS lost
    pps_latency_s: float = 0.0  # mean delay of the host's edge stamp (USB), subtracted
    fix_timeout_s: float = 3.5  # no valid sentence for this long: fix lost
    holdover_ppm: float = 50.0  # bound on the host clock's drift while nothing disciplines it
    fit_pairs: int = 32  # PPS pairs in the offset/rate fit
    require_checksum: bool = True
    error_report_s: float = 60.0  # NMEA errors are logged at most this often
    earliest_year: int = 2010  # a date before this is a GPS week rollover (moved 1024 weeks on)

    def __post_init__(self):
        if self.pps_line not in (None, "DCD", "CTS"):
            raise ValueError(f"pps_line must be DCD, CTS or none, got {self.pps_line!r}")
        if self.pps_polarity not in ("assert", "clear"):
            raise ValueError(f"pps_polarity must be 'assert' or 'clear', "
                             f"got {self.pps_polarity!r}")


@dataclass(frozen=True)
class TimeStamp:
    """UTC of a host instant, with where it came from."""

    utc: float  # POSIX seconds, UTC
    source: str  # TIMESRC: GPS-PPS or GPS-NMEA
    unc_s: float  # TIMEUNC
    fix: bool  # the receiver had a valid fix
    age_s: float  # since the clock model was last disciplined
    holdover: bool  # the source is lost and the last model is being extrapolated
    date_corrected: bool = False  # the receiver's date was moved on by 1024-week rollovers


@dataclass(frozen=True)
class GpsEvent:
    kind: str  # gps_fix, gps_lost, pps_ok, pps_lost, nmea_errors, gps_position, gps_date_rollover,
    # gps_fault, gps_leap_second
    detail: str

