"""GPS time source: UTC for host-clock instants, from NMEA sentences and an optional PPS edge.

How GPS time reaches the laptop (DESIGN.md, "time tags are photon times"):

* The receiver's PPS output (wired to DCD or CTS of the serial port) marks the start of each UTC
  second to well under a microsecond; the host stamps the edge with its own clock (the latency
  is the USB adapter's, well under a millisecond with a 1 ms latency timer).
* The NMEA sentences that follow say *which* second that edge was: their time belongs to the
  previous edge, and they arrive 50-900 ms after it. Alone they give UTC only to a few hundred ms.

So with PPS, each edge gives a pair (host time of the edge, UTC label) and UTC at any host
instant follows from a straight-line fit over recent pairs (offset and host-clock rate):
``TIMESRC = GPS-PPS`` and ``TIMEUNC = pps_unc_s``. Without PPS (none wired, or lost), UTC comes
from the arrival of each second's first sentence, less the NMEA latency (measured while PPS was
there, else the configured one): ``TIMESRC = GPS-NMEA`` with ``TIMEUNC = nmea_unc_s`` (a few
hundred ms), never pretending to millisecond time. When every source is lost the last model
holds over, its uncertainty growing with the host clock's drift bound.

Only sentences of a valid fix discipline the clock: a receiver without a fix prints the time of
its battery-backed clock, which may be seconds off.

Fractional-second labels. Most receivers label their fixes at whole seconds, but some (SiRF,
MTK, Telit, Quectel) compute them at a fixed fraction of the second (``hhmmss.408``), and fast
receivers label 5-10 fixes a second. A label ``N + f`` is the fix at ``f`` seconds after the
edge of second ``N``: with PPS its integer second ``N`` is paired with that edge (the sentences
arrive ``f`` plus their latency after it); without PPS the label gives NMEA-only time as a whole
label does, the latency counted from the fix instant ``N + f``.

Dates. A label's date comes from a dated sentence of its own epoch (RMC, ZDA) or, for epochs
without one (GGA, GNS), from the last dated epoch, a day later when the time of day has wrapped
past midnight since. A date before ``GpsConfig.earliest_year`` is a receiver whose week counter
rolled over (1024 weeks, 19.6 years): it is moved forward by 1024 weeks until plausible, with a
``gps_date_rollover`` event and ``TimeStamp.date_corrected`` set.

UBX. A u-blox receiver mixes binary UBX frames into its NMEA stream (the NEO-M8L sends its time
only in UBX). The bytes go through :class:`.ubx.UbxReader` first: checksum-valid frames are
taken out, the bytes between them go to the NMEA line reader. ``NAV-PVT`` is used like an
NMEA fix sentence (GGA with a date): its UTC, to the millisecond, is the epoch's label, dated
when ``validDate`` is set; it counts as a valid fix only with ``gnssFixOK``, a GNSS or
time-only fix type, ``validTime`` and ``fullyResolved`` (and ``confirmedTime`` where the
receiver reports confirmation), and its position and ellipsoidal height are taken when the fix
has them. ``NAV-TIMEUTC`` with ``validUTC`` is used like ZDA (it dates and labels an epoch, says
nothing about the fix). Other frames are counted in ``errors["ubx_skipped"]``; a NAV-PVT or
NAV-TIMEUTC that does not decode (:class:`.ubx.UbxError`) in ``errors["ubx_invalid"]``.

Nothing a receiver sends can raise here: a line that is not a valid sentence (binary bytes that
are not a UBX frame, out-of-range fields and implausible years included: :mod:`.nmea` checks
every field) is counted in ``errors["bad_sentence"]``; valid proprietary sentences (``$PUBX``,
``$PMTK``, ...) are counted in ``errors["proprietary"]`` and are not errors. Should a valid
sentence (or UBX message) still make the model raise, it is dropped as a fault: counted in
``errors["fault"]``, logged, and reported as a ``gps_fault`` event (at most every
``error_report_s``); ``GpsReceiver.poll`` never lets an exception other than the port's own
reach the capture session.
"""

from .config import GpsConfig, GpsEvent, TimeStamp
from .model import GpsClock
from .receiver import GpsReceiver, PpsWatcher

__all__ = ["GpsConfig", "TimeStamp", "GpsClock", "PpsWatcher", "GpsEvent", "GpsReceiver"]
