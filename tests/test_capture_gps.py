"""The GPS time source (pipelines.capture.gps): UTC of host instants from PPS edges and NMEA."""

from __future__ import annotations

import calendar
import math
import time

import pytest
from fake_link import OneLink
from hypothesis import given, settings
from hypothesis import strategies as st

from pipelines.capture.gps import GpsClock, GpsConfig
from pipelines.capture.nmea import sentence

REAL_LINES = [  # from gpsd's logs: u-blox, Telit (fractional), Humminbird (IN), Ericsson (GNS)
    b"$GNRMC,000941.00,A,4404.13387,N,12118.85628,W,0.029,,100117,,,A*7D\r\n",
    b"$GNGGA,000941.00,4404.13387,N,12118.85628,W,1,12,1.01,1144.8,M,-21.4,M,,*4D\r\n",
    b"$GPRMC,000231.42,A,4829.0005,N,00022.0016,E,0.16,212.28,220899,,,A*59\r\n",
    b"$INGGA,194104,4426.1138,N,07140.5536,W,2,10,0.9,267.9,M,,,,*13\r\n",
    b"$GNZDA,170600.000,06,02,2026,,*4A\r\n",
    b"$GNGNS,170600.000,4111.59880,N,11156.56667,W,AANN,21,0.53,01443.9,-016.5,,*54\r\n",
    b"\xb5\x62\x01\x07\x5c\x00$GNTXT,01,01,02,u-blox AG*4C\r\n",
]
UTC0 = calendar.timegm((2012, 10, 22, 22, 21, 0))
HOST_OFFSET = 3.25  # the laptop clock is 3.25 s ahead of UTC


def epoch_bytes(utc: float, valid: bool = True) -> bytes:
    import time

    tm = time.gmtime(utc)
    hms, date = time.strftime("%H%M%S", tm) + ".00", time.strftime("%d%m%y", tm)
    if not valid:
        return sentence(f"GPRMC,{hms},V,,,,,,,{date},,,N") + sentence(
            f"GPGGA,{hms},,,,,0,00,99.9,,M,,M,,")
    return (sentence(f"GPRMC,{hms},A,4642.6083,N,02335.6123,E,0.0,0.0,{date},,,A")
            + sentence(f"GPGGA,{hms},4642.6083,N,02335.6123,E,1,08,1.0,703.0,M,40.0,M,,"))


def run(gps: GpsClock, seconds: range, *, pps=True, delay=0.35, valid=True, drift_ppm=0.0):
    """Feed a receiver's output for the UTC seconds ``seconds`` (edge, then sentences)."""
    for k in seconds:
        utc = UTC0 + k
        host_edge = utc + HOST_OFFSET + drift_ppm * 1e-6 * k
        if pps:
            gps.on_edge(host_edge)
        gps.feed(epoch_bytes(utc, valid), host_edge + delay)
        gps.update(host_edge + delay + 0.01)
    return host_edge


def test_with_pps_utc_of_a_host_instant_is_exact_and_says_gps_pps():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    last = run(gps, range(10))
    st = gps.stamp(last + 0.5)
    assert st.source == "GPS-PPS" and st.unc_s == pytest.approx(0.001)
    assert st.utc - (UTC0 + 9.5) == pytest.approx(0.0, abs=1e-6)
    assert st.fix and not st.holdover


def test_the_fit_follows_a_drifting_host_clock():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    last = run(gps, range(40), drift_ppm=80.0)
    st = gps.stamp(last + 0.8)  # 0.8 s of a clock running 80 ppm fast
    assert abs(st.utc - (UTC0 + 39 + 0.8 * (1 - 80e-6))) < 2e-6


def test_a_sentence_labels_the_previous_edge_even_when_it_is_read_late():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    run(gps, range(5))
    # second 5: its sentences are read only after the edge of second 6 (a busy host)
    gps.on_edge(UTC0 + 5 + HOST_OFFSET)
    gps.on_edge(UTC0 + 6 + HOST_OFFSET)
    gps.feed(epoch_bytes(UTC0 + 5), UTC0 + 6 + HOST_OFFSET + 0.2)
    gps.feed(epoch_bytes(UTC0 + 6), UTC0 + 6 + HOST_OFFSET + 0.3)
    gps.update(UTC0 + 7 + HOST_OFFSET + 0.1)
    st = gps.stamp(UTC0 + 6.5 + HOST_OFFSET)
    assert st.source == "GPS-PPS" and abs(st.utc - (UTC0 + 6.5)) < 1e-6


def test_without_pps_the_time_is_gps_nmea_with_hundreds_of_ms_uncertainty():
    gps = GpsClock(GpsConfig(pps_line=None, nmea_latency_s=0.35, nmea_unc_s=0.35))
    last = run(gps, range(10), pps=False, delay=0.35)
    st = gps.stamp(last + 0.5)
    assert st.source == "GPS-NMEA" and st.unc_s == pytest.approx(0.35)
    assert abs(st.utc - (UTC0 + 9.5)) < st.unc_s


def test_nmea_latency_measured_while_pps_was_there_is_used_after_pps_is_lost():
    gps = GpsClock(GpsConfig(pps_line="DCD", nmea_latency_s=0.0, holdover_ppm=20000.0))
    run(gps, range(10), delay=0.42)
    last = run(gps, range(10, 40), pps=False, delay=0.42)
    st = gps.stamp(last)
    assert st.source == "GPS-NMEA"  # the held-over PPS model is worse than NMEA by now
    assert abs(st.utc - (UTC0 + 39)) < 0.01


def test_lost_pps_holds_over_with_growing_uncertainty():
    gps = GpsClock(GpsConfig(pps_line="DCD", holdover_ppm=50.0))
    run(gps, range(10))
    last = run(gps, range(10, 70), pps=False)
    st = gps.stamp(last)
    assert st.source == "GPS-PPS" and st.holdover
    assert st.unc_s == pytest.approx(0.001 + 50e-6 * (st.age_s - 2.0))
    assert st.unc_s > 0.003


def test_fix_lost_and_regained_are_events():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    run(gps, range(5))
    run(gps, range(5, 12), pps=False, valid=False)
    run(gps, range(12, 15))
    kinds = [e.kind for e in gps.drain_events()]
    assert kinds == ["gps_fix", "pps_ok", "pps_lost", "gps_lost", "gps_fix", "pps_ok"]


def test_sentences_without_a_fix_do_not_discipline_the_clock():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    run(gps, range(10), valid=False)
    assert gps.stamp(UTC0 + HOST_OFFSET + 10) is None and not gps.fix


def test_garbage_between_sentences_is_counted_and_does_not_stop_the_clock():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    for k in range(10):
        utc = UTC0 + k
        gps.on_edge(utc + HOST_OFFSET)
        data = epoch_bytes(utc)
        if k % 2:
            data = b"\x00\xff$GPRMC,2221" + data[:-5] + b"\r\n"  # a cut line, then a bad one
        gps.feed(data, utc + HOST_OFFSET + 0.3)
        gps.update(utc + HOST_OFFSET + 0.4)
    st = gps.stamp(UTC0 + 9.5 + HOST_OFFSET)
    assert st.source == "GPS-PPS" and abs(st.utc - (UTC0 + 9.5)) < 1e-6
    assert gps.reader.stats["partial"] == 5 and gps.errors["bad_sentence"] == 5
    assert "nmea_errors" in [e.kind for e in gps.drain_events()]


def test_pps_line_and_polarity_are_validated():
    with pytest.raises(ValueError, match="pps_line"):
        GpsConfig(pps_line="RI")
    with pytest.raises(ValueError, match="pps_polarity"):
        GpsConfig(pps_polarity="rising")


def test_fractional_second_labels_give_pps_time():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    for k in range(10):
        utc = UTC0 + k
        gps.on_edge(utc + HOST_OFFSET)
        hms = time.strftime("%H%M%S", time.gmtime(utc)) + ".949"
        gps.feed(sentence(f"GPRMC,{hms},A,4642.6083,N,02335.6123,E,0.0,0.0,221012,,,A"),
                 utc + HOST_OFFSET + 0.949 + 0.04)
        gps.update(utc + HOST_OFFSET + 0.999)
    gps.update(UTC0 + 10.5 + HOST_OFFSET)
    st = gps.stamp(UTC0 + 9.949 + HOST_OFFSET)
    assert st.source == "GPS-PPS" and abs(st.utc - (UTC0 + 9.949)) < 1e-6


@pytest.mark.parametrize("rmc_first", [True, False])
def test_labels_at_midnight_have_the_new_day(rmc_first):
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    day = calendar.timegm((2012, 10, 22, 23, 59, 55))
    for k in range(10):
        utc = day + k
        tm = time.gmtime(utc)
        hms, date = time.strftime("%H%M%S", tm) + ".00", time.strftime("%d%m%y", tm)
        rmc = sentence(f"GPRMC,{hms},A,4642.6083,N,02335.6123,E,0.0,0.0,{date},,,A")
        gga = sentence(f"GPGGA,{hms},4642.6083,N,02335.6123,E,1,08,1.0,703.0,M,40.0,M,,")
        edge = utc + HOST_OFFSET
        gps.on_edge(edge)
        gps.feed(rmc + gga if rmc_first else gga + rmc, edge + 0.3)
        gps.update(edge + 0.31)
        if k >= 3:
            assert abs(gps.stamp(edge - 1.0).utc - (utc - 1)) < 1e-6


def test_a_week_rollover_date_is_moved_on_1024_weeks_and_flagged():
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    rolled = UTC0 - 1024 * 7 * 86400
    for k in range(6):
        tm = time.gmtime(rolled + k)
        hms, date = time.strftime("%H%M%S", tm) + ".00", time.strftime("%d%m%y", tm)
        gps.on_edge(UTC0 + k + HOST_OFFSET)
        gps.feed(sentence(f"GPRMC,{hms},A,4642.6083,N,02335.6123,E,0.0,0.0,{date},,,A"),
                 UTC0 + k + HOST_OFFSET + 0.3)
        gps.update(UTC0 + k + HOST_OFFSET + 0.31)
    st = gps.stamp(UTC0 + 4 + HOST_OFFSET)
    assert abs(st.utc - (UTC0 + 4)) < 1e-6 and st.date_corrected
    assert "gps_date_rollover" in [e.kind for e in gps.drain_events()]


@given(st.lists(st.one_of(st.binary(max_size=80), st.sampled_from(REAL_LINES),
                          st.sampled_from(REAL_LINES).map(lambda b: bytearray(b))
                          .flatmap(lambda b: st.tuples(st.integers(0, len(b) - 1),
                                                       st.integers(0, 255))
                                   .map(lambda iv: bytes(b[:iv[0]]) + bytes([iv[1]])
                                        + bytes(b[iv[0] + 1:])))), max_size=40))
@settings(max_examples=200, deadline=None)
def test_no_input_bytes_raise_in_the_clock(chunks):
    gps = GpsClock(GpsConfig(pps_line="DCD"))
    for k, data in enumerate(chunks):
        gps.on_edge(UTC0 + k + HOST_OFFSET)
        gps.feed(data, UTC0 + k + HOST_OFFSET + 0.3)
        gps.update(UTC0 + k + HOST_OFFSET + 0.4)
        gps.stamp(UTC0 + k + HOST_OFFSET + 0.5)


# -- a bad sentence is a logged fault, never an exception (issue 16 item 7) ------------------

class _Port:
    def __init__(self):
        self.buf = bytearray()

    @property
    def in_waiting(self):
        return len(self.buf)

    def read(self, n):
        out, self.buf = bytes(self.buf[:n]), self.buf[n:]
        return out


class _Clock:
    def __init__(self, t):
        self.t = t

    def now(self):
        return self.t


def receiver():
    from pipelines.capture.gps import GpsReceiver

    port, clock = _Port(), _Clock(UTC0 + HOST_OFFSET)
    return GpsReceiver(OneLink(port, generation=0), GpsConfig(pps_line=None), clock), port, clock


def test_a_zda_of_year_0000_is_a_bad_sentence_not_an_exception():
    # issue 16: accepted by the parser, then ValueError in the clock, out of the session
    gps, port, clock = receiver()
    port.buf += sentence("GPZDA,222100.00,01,01,0000,00,00")
    gps.poll()
    assert gps.model.errors["bad_sentence"] == 1 and gps.model.date is None
    assert [e.kind for e in gps.model.drain_events()] == ["nmea_errors"]


@pytest.mark.parametrize("body", [
    "GPGGA,222100.00,4642.6083,N,02335.6123,E,1,08,1.0,nan,M,40.0,M,,",
    "GPGGA,222100.00,4642.6083,N,02335.6123,E,1,08,1.0,inf,M,40.0,M,,",
    "GPGGA,222100.00,-130.00,N,02335.6123,E,1,08,1.0,703.0,M,40.0,M,,",
    "GPGGA,222100.00,4642.6083,N,02335.6123,E,-1,08,1.0,703.0,M,40.0,M,,",
])
def test_reported_bad_fixes_give_no_position(body):
    gps, port, clock = receiver()
    port.buf += sentence(body)
    gps.poll()
    assert gps.model.errors["bad_sentence"] == 1
    assert gps.model.position is None and gps.model.alt_msl_m is None


def test_a_sentence_the_model_cannot_use_is_a_logged_fault(monkeypatch, caplog):
    gps, port, clock = receiver()

    def broken(self, date):
        raise ValueError("year 0 is out of range")

    monkeypatch.setattr(GpsClock, "_plausible_day", broken)
    with caplog.at_level("WARNING", logger="skyrange.capture.gps"):
        for k in range(4):
            clock.t = UTC0 + k + HOST_OFFSET + 0.3
            port.buf += epoch_bytes(UTC0 + k)
            gps.poll()  # never raises
    assert gps.model.errors["fault"] >= 1
    faults = [e for e in gps.model.drain_events() if e.kind == "gps_fault"]
    assert len(faults) == 1 and "ValueError: year 0 is out of range" in faults[0].detail
    assert "could not be used" in caplog.text
    assert gps.model.fix  # the fix itself was still seen


def test_a_failing_clock_update_is_a_fault_not_an_exception(monkeypatch):
    gps, port, clock = receiver()

    def broken(self, t_host):
        raise ZeroDivisionError("model bug")

    monkeypatch.setattr(GpsClock, "update", broken)
    gps.poll()
    assert gps.model.errors["fault"] == 1
    assert [e.kind for e in gps.model.drain_events()] == ["gps_fault"]


def _mutate(line: bytes, field: int, text: str) -> bytes:
    body = line.decode("latin-1").strip().lstrip("$").rsplit("*", 1)[0]
    parts = body.split(",")
    parts[field % len(parts)] = text
    return sentence(",".join(parts)) if all(32 <= ord(c) < 127 for c in text) else line


@given(st.lists(st.tuples(st.sampled_from(REAL_LINES[:6]), st.integers(1, 20),
                          st.sampled_from(["nan", "inf", "-1", "0000", "-130.00", "9999", "",
                                           "1e9", "99", "60.5", "N", "Z", "x"])),
                max_size=30))
@settings(max_examples=200, deadline=None)
def test_poll_never_raises_on_mutated_real_sentences(edits):
    gps, port, clock = receiver()
    for k, (line, field, text) in enumerate(edits):
        clock.t = UTC0 + k * 0.5 + HOST_OFFSET
        port.buf += _mutate(line, field, text)
        gps.poll()
        gps.stamp(clock.t)
    assert gps.model.errors["fault"] == 0  # the parser refuses them all before the model
    if gps.model.position is not None:
        lat, lon, h = gps.model.position
        assert -90 <= lat <= 90 and -180 <= lon <= 180 and (h is None or math.isfinite(h))


# -- a leap second ----------------------------------------------------------------------------

def _leap_night(gps_model, seconds_after: int):
    """Labels 2016-12-31 23:59:40 .. 23:59:60 then 2017-01-01 00:00:00 on, one PPS edge per
    physical second (host 1000 + k); returns the host time of the label 00:00:00's edge."""
    from pipelines.capture.nmea import sentence as nmea_sentence

    def ep(hms, date):
        return (nmea_sentence(f"GPRMC,{hms},A,4642.6083,N,02335.6123,E,0.0,0.0,{date},,,A")
                + nmea_sentence(f"GPGGA,{hms},4642.6083,N,02335.6123,E,1,08,1.0,703.0,M,"
                                "40.0,M,,"))

    labels = [(f"2359{s:02d}.00", "311216") for s in range(40, 61)]
    labels += [(f"{s // 3600:02d}{s // 60 % 60:02d}{s % 60:02d}.00", "010117")
               for s in range(seconds_after)]
    for k, (hms, d) in enumerate(labels):
        edge = 1000.0 + k
        gps_model.on_edge(edge)
        gps_model.feed(ep(hms, d), edge + 0.3)
        gps_model.update(edge + 0.31)
    return 1000.0 + 21


@pytest.mark.parametrize("after", [20, 180])
def test_after_a_leap_second_pps_stamps_are_within_1_ms_of_the_truth(after):
    import calendar

    g = GpsClock(GpsConfig(pps_line="DCD"))
    midnight_edge = _leap_night(g, after)
    day = calendar.timegm((2017, 1, 1, 0, 0, 0))
    for k in range(3, after):  # from a few seconds after the leap on
        st = g.stamp(midnight_edge + k + 0.5)
        assert st.source == "GPS-PPS"
        assert abs(st.utc - (day + k + 0.5)) < 1e-3, k
