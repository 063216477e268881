"""The real-port wrapper (pipelines.capture.ports.open_serial): an unplugged device raises only
PortError from every operation, so that each driver handles it as a fault."""

from __future__ import annotations

import os
import sys

import pytest
from fake_link import OneLink

from pipelines.capture.clock import SystemClock, VirtualClock
from pipelines.capture.gps import GpsConfig, GpsReceiver
from pipelines.capture.nexstar import MountError, NexStar
from pipelines.capture.ports import Link, PortError, open_serial
from pipelines.capture.trigger import CameraTrigger, TriggerConfig

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs a Linux pty")


def hung_up_port():
    """A port on a pty whose master is closed: what a Linux tty of an unplugged adapter is."""
    import pty

    master, slave = pty.openpty()
    port = open_serial(os.ttyname(slave))
    os.close(slave)
    os.close(master)
    return port


@pytest.mark.parametrize("what", ["in_waiting", "rts", "dtr", "reset_input_buffer", "read",
                                  "cd"])
def test_every_operation_on_a_hung_up_port_raises_port_error(what):
    port = hung_up_port()
    ops = {"in_waiting": lambda: port.in_waiting, "rts": lambda: setattr(port, "rts", True),
           "dtr": lambda: setattr(port, "dtr", True), "reset_input_buffer":
           port.reset_input_buffer, "read": lambda: port.read(10), "cd": lambda: port.cd}
    with pytest.raises(PortError) as info:
        ops[what]()
    assert str(info.value)  # the message is kept
    port.close()


def test_gps_poll_hands_an_unplug_to_its_link():
    link = OneLink(hung_up_port())
    GpsReceiver(link, GpsConfig(pps_line=None), SystemClock()).poll()  # does not raise
    assert len(link.failures) == 1 and isinstance(link.failures[0], PortError)


def test_a_mount_command_on_an_unplugged_port_is_a_port_error():
    with pytest.raises((MountError, PortError)) as info:
        NexStar(hung_up_port(), SystemClock()).echo("k")
    assert isinstance(info.value, PortError)


def test_the_trigger_on_an_unplugged_port_raises_port_error():
    port = hung_up_port()
    with pytest.raises(PortError):
        CameraTrigger(port, TriggerConfig(focus_line="DTR"), SystemClock())
    with pytest.raises(PortError):
        _bare(port).expose(0.0, 1.0)
    link = Link("trigger", lambda: port, VirtualClock(0.0))
    link.port()
    link.failed(PortError("gone"))  # closing a hung-up port raises nothing
    assert link.current is None


def _bare(port):
    trig = object.__new__(CameraTrigger)
    trig.port, trig.config, trig.clock = port, TriggerConfig(focus_line="DTR"), SystemClock()
    trig.wait_until = lambda t: None
    trig._active, trig.opened = True, None
    return trig
