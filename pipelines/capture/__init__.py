"""Live capture (issue 7): GPS time, camera trigger and mount over serial, frames from the
camera's tether folder into the archive, and a simulated rig for tests and rehearsals.

Protocol modules are pure and tested byte by byte (:mod:`.nmea`, :mod:`.nexstar`, the line
logic of :mod:`.trigger`, the clock model of :mod:`.gps`); the transports are thin pyserial
(:mod:`.ports`). :mod:`.session` runs a station's night through a clock it is given (its
schedule's :mod:`.slots`, the mount in :mod:`.pointing`, the frames in :mod:`.exposure`), so
:mod:`.simrig` can rehearse a night on a virtual clock. The capture imports no
image-processing stage (DESIGN.md).
"""

from .caplog import CaptureLog
from .clock import Clock, SystemClock, VirtualClock
from .config import StationConfig, read_station_config
from .session import CaptureSession, CaptureSummary
from .slots import plan_slots

__all__ = ["CaptureLog", "CaptureSession", "CaptureSummary", "Clock", "StationConfig",
           "SystemClock", "VirtualClock", "plan_slots", "read_station_config"]
