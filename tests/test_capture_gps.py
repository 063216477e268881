"""The GPS time source (pipelines.capture.gps): UTC of host instants from PPS edges and NMEA."""

from __future__ import annotations

import calendar

import pytest

from pipelines.capture.gps import GpsClock, GpsConfig
from pipelines.capture.nmea import sentence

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
