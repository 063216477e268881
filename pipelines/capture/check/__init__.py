"""``skyrange check``: is a station ready for the night? Run it at dusk.

Checks, in order, each problem said in plain words with what to do about it:

1. the configuration file is valid, names a station of the night, and there is a schedule
   that has not ended; the tether folder can be written;
2. the devices answer: the GPS receiver sends valid NMEA, the trigger adapter's lines can be
   set (the shutter is not fired), the mount echoes, gives its version and is aligned;
3. GPS fix and time source: a valid fix, PPS edges (GPS-PPS time to 1 ms) or only NMEA (time to
   a few hundred ms: said so), the receiver's position against the manifest's station;
4. disk space for the schedule: every scheduled frame plus the reserve (``min_free_mb``);
5. catalog coverage: the reference stars the catalog stage would find in each scheduled region
   (the night's local catalog file, or the cached online answers).

The checks run on the clock and the port opener they are given, so the simulated rig (with its
faults) stands in for the devices in the tests, as it does for the capture.
"""

from .report import OK, PROBLEM, WARN, CheckReport, Finding
from .station import check_config_file, check_simulated, check_station

__all__ = ["Finding", "CheckReport", "check_station", "check_config_file", "check_simulated",
           "OK", "WARN", "PROBLEM"]
