"""The camera trigger (pipelines.capture.trigger): which line moves, when, and which way."""

from __future__ import annotations

import pytest

from pipelines.capture.clock import VirtualClock
from pipelines.capture.ports import VirtualPort
from pipelines.capture.trigger import CameraTrigger, TriggerConfig


class Recorder:
    """A device on the cable: records (true time, line, level) of every host line change."""

    def __init__(self, clock):
        self.clock, self.changes = clock, []

    def on_line(self, name, level):
        self.changes.append((round(self.clock.true_time - 1000.0, 6), name, level))


def rig(**cfg):
    clock = VirtualClock(1000.0)
    dev = Recorder(clock)
    port = VirtualPort(clock, dev)
    return clock, dev, CameraTrigger(port, TriggerConfig(**cfg), clock)


def test_pulse_mode_closes_the_shutter_line_briefly_at_the_given_time():
    clock, dev, trig = rig(shutter_line="RTS", mode="pulse", pulse_s=0.2)
    rec = trig.expose(1002.0, exptime_s=5.0)
    assert dev.changes == [(2.0, "rts", True), (2.2, "rts", False)]
    assert rec.open_host == 1002.0 and rec.close_host == pytest.approx(1002.2)


def test_bulb_mode_holds_the_line_for_the_exposure_time():
    clock, dev, trig = rig(shutter_line="DTR", mode="bulb")
    rec = trig.expose(1001.0, exptime_s=5.0)
    assert dev.changes == [(1.0, "dtr", True), (6.0, "dtr", False)]
    assert rec.close_host - rec.open_host == pytest.approx(5.0)


def test_polarity_clear_releases_the_line_to_expose():
    clock, dev, trig = rig(shutter_line="RTS", polarity="clear")
    assert dev.changes == [(0.0, "rts", True)]  # idle: contact open = line asserted
    trig.expose(1001.0, exptime_s=1.0)
    assert dev.changes[1:] == [(1.0, "rts", False), (1.2, "rts", True)]


def test_focus_line_closes_before_the_shutter_and_opens_after():
    clock, dev, trig = rig(shutter_line="RTS", focus_line="DTR", focus_lead_s=0.5)
    trig.expose(1002.0, exptime_s=1.0)
    assert dev.changes == [(1.5, "dtr", True), (2.0, "rts", True), (2.2, "rts", False),
                           (2.2, "dtr", False)]


def test_a_configured_line_latency_is_sent_early_and_added_to_the_stamp():
    clock, dev, trig = rig(shutter_line="RTS", line_latency_s=0.0004)
    rec = trig.expose(1002.0, exptime_s=1.0)
    assert dev.changes[0] == (pytest.approx(1.9996), "rts", True)
    assert rec.open_host == pytest.approx(1002.0)


def test_lines_are_validated():
    with pytest.raises(ValueError, match="shutter_line"):
        TriggerConfig(shutter_line="CTS")
    with pytest.raises(ValueError, match="focus_line"):
        TriggerConfig(shutter_line="RTS", focus_line="RTS")
    with pytest.raises(ValueError, match="mode"):
        TriggerConfig(mode="burst")
