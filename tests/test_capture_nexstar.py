"""The NexStar serial protocol (pipelines.capture.nexstar), byte by byte."""

from __future__ import annotations

import pytest

from pipelines.capture.clock import VirtualClock
from pipelines.capture.nexstar import (
    MountConfig,
    MountError,
    MountTimeout,
    NexStar,
    decode_fraction,
    decode_radec_precise,
    encode_fraction,
    encode_goto_precise,
)
from pipelines.capture.ports import VirtualPort


class Scripted:
    """A hand controller that answers from a script: {command bytes: reply bytes}."""

    def __init__(self, clock, script, silent_for=0):
        self.clock, self.script, self.silent_for = clock, script, silent_for
        self.port, self.received = None, []

    def on_bytes(self, data):
        self.received.append(data)
        if self.silent_for:
            self.silent_for -= 1
            return
        reply = self.script[data]
        self.clock.call_later(0.01, lambda: self.port.feed(reply))


def mount(script, silent_for=0, **cfg):
    clock = VirtualClock(0.0)
    dev = Scripted(clock, script, silent_for)
    dev.port = VirtualPort(clock, dev)
    return NexStar(dev.port, clock, MountConfig(**cfg)), dev, clock


def test_fractions_of_a_revolution_in_32_bit_hex():
    assert encode_fraction(180.0) == "80000000"
    assert encode_fraction(90.0) == "40000000"
    assert encode_fraction(-10.0) == encode_fraction(350.0) == "F8E38E39"
    assert decode_fraction("40000000") == 90.0
    assert decode_fraction("4000") == 90.0  # the 16-bit form


def test_goto_precise_command_bytes():
    assert encode_goto_precise(16.91, 30.5) == b"r0C065F1E,15B05B06"
    with pytest.raises(ValueError):
        encode_goto_precise(0.0, 91.0)


def test_precise_radec_reply_negative_declination():
    ra, dec = decode_radec_precise(b"34AB0500,F8E38E39")
    assert ra == pytest.approx(0x34AB0500 / 2**32 * 360) and dec == pytest.approx(-10.0)
    with pytest.raises(MountError):
        decode_radec_precise(b"34AB0500;12CE0500")


def test_echo_version_alignment_and_tracking_mode():
    m, dev, _ = mount({b"Kx": b"x#", b"V": bytes([4, 35]) + b"#", b"J": b"\x01#",
                       b"t": b"\x02#", b"T\x03": b"#"})
    assert m.echo("x")
    assert m.version() == (4, 35)  # minor 35 is a '#' byte: the length decides
    assert m.alignment_complete()
    assert m.tracking_mode() == 2
    m.set_tracking_mode(3)
    assert dev.received == [b"Kx", b"V", b"J", b"t", b"T\x03"]


def test_goto_and_goto_in_progress():
    m, dev, _ = mount({b"r0C065F1E,15B05B06": b"#", b"L": b"1#", b"M": b"#",
                       b"e": b"0C065F00,15B05B00#"})
    m.goto_radec(16.91, 30.5)
    assert m.goto_in_progress()
    m.cancel_goto()
    ra, dec = m.get_radec()
    assert ra == pytest.approx(16.91, abs=1e-5) and dec == pytest.approx(30.5, abs=1e-5)


def test_a_silent_mount_is_retried_then_a_timeout_is_raised():
    m, dev, clock = mount({b"e": b"0C065F00,15B05B00#"}, silent_for=10, timeout_s=0.5,
                          retries=2)
    with pytest.raises(MountTimeout, match="3 attempts"):
        m.get_radec()
    assert dev.received == [b"e", b"e", b"e"]
    assert clock.true_time == pytest.approx(1.5, abs=0.01)


def test_one_lost_reply_is_covered_by_a_retry():
    m, dev, _ = mount({b"Kx": b"x#"}, silent_for=1, timeout_s=0.5, retries=1)
    assert m.echo("x") and dev.received == [b"Kx", b"Kx"]


def test_a_malformed_reply_is_an_error_not_a_position():
    m, _, _ = mount({b"L": b"7#"}, retries=0)
    with pytest.raises(MountError, match="'0' or '1'"):
        m.goto_in_progress()
