"""A simulated station rig: GPS (NMEA + PPS), NexStar mount and camera on virtual serial ports,
on a virtual clock, with faults on demand. For tests and rehearsals (``skyrange rehearse``).

The capture code runs unchanged against it: it opens ``sim:gps``, ``sim:trigger`` and
``sim:mount`` through :meth:`SimRig.open`, reads the host clock of the
:class:`~pipelines.capture.clock.VirtualClock` (deliberately off UTC and drifting), and finds
the camera's files in a real tether folder. The rig records the truth: the true UTC of every
PPS edge and of every shutter opening, to check the capture's time tags against.

The camera renders, with :func:`pipelines.simulate.render.render_frame`, what it sees when its
shutter opens: the night's catalog stars and element sets through the mount's pointing (the
geometry of :mod:`pipelines.simulate.night`: apparent places at mid-exposure, a camera fixed on
the sky, satellites one light-time late), and writes it to the tether folder a little after
the exposure, in two parts (a file being written is not yet a frame).
"""

from .camera import SimCamera
from .faults import Faults
from .gps import GPS_RECEIVERS, SimGps
from .mount import HAND_CONTROLLERS, SimMount
from .rig import SimRig
from .sky import SimSky, load_sky

__all__ = ["Faults", "SimRig", "SimGps", "GPS_RECEIVERS", "SimMount", "SimCamera", "SimSky",
           "HAND_CONTROLLERS", "load_sky"]
