"""The GPS clock model: NMEA sentences and UBX messages grouped into epochs, dated, paired with
PPS edges, and UTC of any host instant from a fit over the pairs (or from NMEA arrival alone);
the whole model is described in :mod:`pipelines.capture.gps`."""

from __future__ import annotations

import calendar
import logging
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..nmea import Gga, Gns, LineReader, NmeaError, Proprietary, Rmc, Zda, parse
from ..ubx import NavPvt, NavTimeUtc, UbxError, UbxFrame, UbxReader, decode
from .config import GpsConfig, GpsEvent, TimeStamp

__all__ = ["GpsClock"]

log = logging.getLogger("skyrange.capture.gps")


@dataclass
class _Epoch:
    label_s: float  # time of day of the sentences
    arrival: float  # host time of the first sentence of the epoch
    valid: bool = False
    date: tuple[int, int, int] | None = None  # from a dated sentence of this epoch


@dataclass
class GpsClock:
    """The clock model and fix state, fed with bytes and PPS edges (both host-stamped)."""

    config: GpsConfig = field(default_factory=GpsConfig)
    reader: LineReader = field(default_factory=LineReader)
    ubx: UbxReader = field(default_factory=UbxReader)

    def __post_init__(self):
        self.edges: deque[float] = deque(maxlen=8)
        self.pairs: deque[tuple[float, float]] = deque(maxlen=self.config.fit_pairs)
        self.nmea_offsets: deque[float] = deque(maxlen=16)
        self.latencies: deque[float] = deque(maxlen=32)
        self.events: list[GpsEvent] = []
        self.date: tuple[int, int, int] | None = None  # the last date the receiver sent
        self._date_ref: tuple[float, float] | None = None  # (POSIX day start, time of day)
        self.rollover_weeks = 0  # weeks added to the receiver's dates (0: none)
        self.epoch: _Epoch | None = None
        self.last_valid = -float("inf")
        self.last_edge = -float("inf")
        self.last_pair = -float("inf")
        self.last_nmea = -float("inf")
        self.fix = False
        self.pps_ok = False
        # (lat, lon, height above the ellipsoid or None when the receiver gives no geoid
        # separation: then only alt_msl_m, above mean sea level, is known)
        self.position: tuple[float, float, float | None] | None = None
        self.alt_msl_m: float | None = None
        self._gga_position = False  # a GGA/GNS fix has given the position (with height)
        self._mismatch = 0  # valid labels in a row that the PPS model does not predict
        self.sats_used: int | None = None
        self.errors = {"bad_sentence": 0, "implausible_date": 0, "proprietary": 0, "fault": 0,
                       "ubx_skipped": 0, "ubx_invalid": 0}
        self._reported_errors = 0
        self._errors_reported_at = -float("inf")
        self._fault_reported_at = -float("inf")
        self._fit: tuple[float, float, float] | None = None  # (host0, offset, rate)

    # -- inputs -------------------------------------------------------------------------------
    def on_edge(self, t_host: float) -> None:
        """A PPS on-time edge stamped at host time ``t_host``."""
        t_host -= self.config.pps_latency_s
        self.edges.append(t_host)
        self.last_edge = t_host

    def feed(self, data: bytes, t_host: float) -> None:
        """Bytes from the receiver, arrived at host time ``t_host`` (any bytes: never raises
        for what they hold)."""
        for item in self.ubx.feed(data):
            if isinstance(item, UbxFrame):
                self._frame(item, t_host)
            else:
                self._lines(item, t_host)

    def _frame(self, fr: UbxFrame, t_host: float) -> None:
        try:
            msg = decode(fr)
        except UbxError as exc:
            self.errors["ubx_invalid"] += 1
            log.debug("UBX: %s", exc)
            return
        if msg is None:
            self.errors["ubx_skipped"] += 1
            return
        try:
            self._sentence(msg, t_host)
        except Exception as exc:  # noqa: BLE001 - the model's bug, not the session's
            self.fault(exc, f"UBX {fr.name}", t_host)

    def _lines(self, data: bytes, t_host: float) -> None:
        for raw in self.reader.feed(data, t_host):
            try:
                msg = parse(raw.text, require_checksum=self.config.require_checksum)
            except NmeaError as exc:
                self.errors["bad_sentence"] += 1
                log.debug("NMEA: %s: %r", exc, raw.text[:40])
                continue
            if isinstance(msg, Proprietary):
                self.errors["proprietary"] += 1
            elif msg is not None:
                try:
                    self._sentence(msg, raw.t_host)
                except Exception as exc:  # noqa: BLE001 - the model's bug, not the session's
                    self.fault(exc, f"sentence {raw.text[:40]!r}", raw.t_host)

    def fault(self, exc: Exception, what: str, t_host: float) -> None:
        """``what`` made the model raise ``exc``: count it, log it, report it (rate-limited).

        The sentence is dropped (what the model had taken from it before raising stays).
        """
        self.errors["fault"] += 1
        n = self.errors["fault"]
        log.debug("GPS fault %d: %s raised %s: %s", n, what, type(exc).__name__, exc)
        if n == 1 or t_host - self._fault_reported_at >= self.config.error_report_s:
            self._fault_reported_at = t_host
            log.warning("GPS: %s could not be used (%s: %s); dropped, %d so far",
                        what, type(exc).__name__, exc, n, exc_info=exc)
            self.events.append(GpsEvent(
                "gps_fault", f"{what} could not be used ({type(exc).__name__}: {exc}): "
                             f"dropped, {n} so far"))

    def _sentence(self, msg: Rmc | Gga | Gns | Zda | NavPvt | NavTimeUtc, t_host: float) -> None:
        dated = isinstance(msg, (Rmc, Zda, NavPvt, NavTimeUtc)) and msg.date is not None
        if dated:
            self.date = msg.date
        if msg.time_s is None:
            return
        tod = msg.time_s
        if self.epoch is None or abs(tod - self.epoch.label_s) > 1e-6:
            self._close_epoch()
            self.epoch = _Epoch(tod, t_host)
        if dated:
            self.epoch.date = msg.date
        if isinstance(msg, (Gga, Gns, NavPvt)):
            if msg.valid and msg.lat_deg is not None and msg.lon_deg is not None:
                self.position = (msg.lat_deg, msg.lon_deg, msg.height_m)
                self.alt_msl_m = msg.alt_m
                self._gga_position = True
            self.sats_used = msg.sats_used
        elif isinstance(msg, Rmc) and msg.valid and not self._gga_position \
                and msg.lat_deg is not None and msg.lon_deg is not None:
            self.position = (msg.lat_deg, msg.lon_deg, None)  # RMC has no height
        if getattr(msg, "valid", False):  # ZDA and NAV-TIMEUTC say nothing about the fix
            self.epoch.valid = True
            self.last_valid = t_host

    def _close_epoch(self) -> None:
        ep, self.epoch = self.epoch, None
        if ep is None:
            return
        day0 = self._day_start(ep)
        if day0 is None or not ep.valid:
            return
        self.last_nmea = ep.arrival
        self._associate(day0 + ep.label_s, ep.arrival)

    def _day_start(self, ep: _Epoch) -> float | None:
        """POSIX time of the start of the UTC day of epoch ``ep``, or None if not known yet."""
        if ep.date is not None:
            day0 = self._plausible_day(ep.date)
        elif self._date_ref is None:
            return None
        else:
            day0, ref_tod = self._date_ref
            if ep.label_s < ref_tod - 43200:
                day0 += 86400.0  # midnight passed since the last dated epoch
            elif ep.label_s > ref_tod + 43200:
                day0 -= 86400.0  # a late epoch of the day before
        if day0 is not None:
            self._date_ref = (day0, ep.label_s)
        return day0

    def _plausible_day(self, date: tuple[int, int, int]) -> float | None:
        """The start of ``date``'s day, moved on by 1024-week rollovers when it is too early."""
        y, m, d = date
        if y < 1980:  # before GPS time began: not a date a receiver can mean
            self.errors["implausible_date"] += 1
            return None
        day0 = float(calendar.timegm((y, m, d, 0, 0, 0)))
        earliest = calendar.timegm((self.config.earliest_year, 1, 1, 0, 0, 0))
        weeks = 0
        while day0 < earliest:
            day0 += _ROLLOVER_S
            weeks += 1024
        if weeks != self.rollover_weeks:
            self.rollover_weeks = weeks
            if weeks:
                fixed = time.strftime("%Y-%m-%d", time.gmtime(day0))
                self.events.append(GpsEvent(
                    "gps_date_rollover",
                    f"receiver date {y:04d}-{m:02d}-{d:02d} is before "
                    f"{self.config.earliest_year}: a GPS week rollover, moved on {weeks} weeks "
                    f"to {fixed} (times flagged)"))
        return day0

    def _associate(self, label: float, arrival: float) -> None:
        # label = N + f: the fix at f s after the edge of second N (f = 0 for whole labels)
        second = float(math.floor(label + 1e-6))
        frac = max(label - second, 0.0)
        self.nmea_offsets.append(label - arrival)
        cands = [e for e in self.edges
                 if 0 < arrival - (e + frac) < self.config.nmea_max_delay_s]
        edge = None
        if self._fit is not None and arrival - self.last_pair < 30.0:
            # a model exists: the edge whose predicted UTC is the label's second, whatever
            # the delay
            for e in reversed(self.edges):
                if abs(self._predict(e) - second) < 0.1:
                    edge = e
                    break
            if edge is not None and self._repeated_label(edge, arrival):
                # a new epoch labels the second of the last paired edge although a later edge
                # came: a leap second (23:59:60 and the next day's 00:00:00 are one POSIX
                # second; some receivers repeat 23:59:59). The model would pair every later
                # label with the edge one second early: it starts again from the delay window
                self.pairs.clear()
                self._fit = None
                self._mismatch = 0
                self.events.append(GpsEvent("gps_leap_second", "a label repeated its POSIX "
                                            "second (a leap second): the PPS model restarts"))
                edge = cands[0] if len(cands) == 1 else None
                if edge is None:
                    return
            self._mismatch = 0 if edge is not None else self._mismatch + 1
            if edge is None and self._mismatch >= 3 and len(cands) == 1:
                edge = cands[0]  # the labels moved for good (a receiver restart): start again
        elif len(cands) == 1:
            edge = cands[0]
        if edge is None:
            return
        if self.pairs and self.pairs[-1][0] == edge:
            return
        if self.pairs:
            de, dl = edge - self.pairs[-1][0], second - self.pairs[-1][1]
            if abs(de - dl) > 0.01:  # a glitch, or a label of another edge: start again
                self.pairs.clear()
        self.pairs.append((edge, second))
        self.latencies.append(arrival - edge - frac)
        self.last_pair = arrival
        if len(self.pairs) >= 2:
            self._refit()

    def _repeated_label(self, edge: float, arrival: float) -> bool:
        """Whether a label the model puts on ``edge`` repeats the last pair's second: a new
        epoch (not a resend) while a later edge, the one it belongs to, has come."""
        if not self.pairs or self.pairs[-1][0] != edge or arrival - self.last_pair < 0.5:
            return False
        return any(e > edge + 0.5 and e < arrival for e in self.edges)

    def _refit(self) -> None:
        e = np.array([p[0] for p in self.pairs])
        lab = np.array([p[1] for p in self.pairs])
        h0 = e[-1]
        if len(e) >= 3 and e[-1] - e[0] > 2.0:
            rate, off = np.polyfit(e - h0, lab - e, 1)
        else:
            rate, off = 0.0, float(lab[-1] - e[-1])
        self._fit = (float(h0), float(off), float(rate))

    def _predict(self, t_host: float) -> float:
        h0, off, rate = self._fit
        return t_host + off + rate * (t_host - h0)

    # -- state --------------------------------------------------------------------------------
    def update(self, t_host: float) -> None:
        """Re-evaluate fix and PPS state at ``t_host``; changes go to ``events``."""
        if self.epoch is not None and t_host - self.epoch.arrival > 0.99:
            self._close_epoch()
        fix = t_host - self.last_valid < self.config.fix_timeout_s
        if fix != self.fix:
            self.fix = fix
            if fix:
                sats = f", {self.sats_used} satellites used" if self.sats_used else ""
                pos = ("" if self.position is None else
                       f", at {self.position[0]:.5f} {self.position[1]:.5f}")
                self.events.append(GpsEvent("gps_fix", f"GPS fix{sats}{pos}"))
            else:
                self.events.append(GpsEvent(
                    "gps_lost", f"no valid GPS fix for {self.config.fix_timeout_s:g} s: "
                                "frames flagged, time held over from the last fix"))
        if self.config.pps_line is not None:
            # edges keep coming, and the model still knows which second they are
            pps = (t_host - self.last_edge < self.config.pps_timeout_s
                   and t_host - self.last_pair < self.config.pps_label_timeout_s)
            if pps != self.pps_ok:
                self.pps_ok = pps
                self.events.append(GpsEvent(
                    "pps_ok" if pps else "pps_lost",
                    f"PPS on {self.config.pps_line}: time from PPS edges" if pps else
                    f"no PPS edge on {self.config.pps_line} for "
                    f"{self.config.pps_timeout_s:g} s: time held over, then from NMEA"))
        bad = self.errors["bad_sentence"] + self.reader.stats["partial"] + \
            self.reader.stats["too_long"] + (self.reader.stats["garbage_bytes"] > 0) + \
            self.errors["ubx_invalid"]
        if bad > self._reported_errors and (
                self._reported_errors == 0
                or t_host - self._errors_reported_at >= self.config.error_report_s):
            self._errors_reported_at = t_host
            st = self.reader.stats
            self.events.append(GpsEvent(
                "nmea_errors", f"{self.errors['bad_sentence']} bad sentences, "
                               f"{st['partial']} partial lines, {st['too_long']} over-long, "
                               f"{st['garbage_bytes']} garbage bytes, "
                               f"{self.errors['ubx_invalid']} invalid UBX messages so far "
                               "(dropped)"))
            self._reported_errors = bad

    def synced(self) -> bool:
        return self._fit is not None or bool(self.nmea_offsets)

    def stamp(self, t_host: float) -> TimeStamp | None:
        """UTC of host instant ``t_host``, or None if the GPS has never given time."""
        c = self.config
        drift = c.holdover_ppm * 1e-6
        fix = self.fix
        pps_unc_now = None
        if self._fit is not None:
            # an edge is paired up to ~2 s after it happened (its sentences, then the next)
            age = max(t_host - self.pairs[-1][0], 0.0)
            pps_unc_now = c.pps_unc_s + drift * max(age - 2.0, 0.0)
        nmea_fresh = t_host - self.last_nmea < c.fix_timeout_s and bool(self.nmea_offsets)
        if pps_unc_now is not None and (pps_unc_now < c.nmea_unc_s or not nmea_fresh):
            holdover = t_host - self.last_edge > c.pps_timeout_s
            return TimeStamp(self._predict(t_host), "GPS-PPS", pps_unc_now, fix, age, holdover,
                             self.rollover_weeks > 0)
        if self.nmea_offsets:
            latency = float(np.median(self.latencies)) if len(self.latencies) >= 4 \
                else c.nmea_latency_s
            # the first sentence of a second arrives `latency` after the edge it labels
            off = float(np.median(self.nmea_offsets)) + latency
            age = max(t_host - self.last_nmea, 0.0)
            unc = c.nmea_unc_s + drift * max(age - 2.0, 0.0)
            return TimeStamp(t_host + off, "GPS-NMEA", unc, fix, age, not nmea_fresh,
                             self.rollover_weeks > 0)
        return None

    def drain_events(self) -> list[GpsEvent]:
        out, self.events = self.events, []
        return out


_ROLLOVER_S = 1024 * 7 * 86400.0  # the GPS week counter of the legacy message wraps at 1024
