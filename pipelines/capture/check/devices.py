"""The checks of the devices: the GPS receiver (valid NMEA, fix, PPS, its position against the
manifest's), the trigger adapter (its lines set, the shutter not fired) and the mount."""

from __future__ import annotations

import contextlib
import math

from ..gps import GpsReceiver
from ..nexstar import MountError, NexStar
from ..ports import Link, PortError
from ..trigger import CameraTrigger, idle_lines
from .report import OK, PROBLEM, WARN

__all__ = ["check_devices"]


def _open(topic, name, spec, opener, rep) -> object | None:
    try:
        return opener(spec.url, spec.baudrate)
    except (OSError, ValueError) as exc:
        rep.add(topic, PROBLEM, f"cannot open {spec.url} ({exc}): is the {name} plugged in, "
                                "and is this its port?")
        return None


def check_devices(config, manifest, station, clock, opener, listen_s, rep) -> None:
    _check_gps(config, manifest, station, clock, opener, listen_s, rep)
    _check_trigger(config, clock, opener, rep)
    _check_mount(config, clock, opener, rep)


def _check_gps(config, manifest, station, clock, opener, listen_s, rep) -> None:
    spec = config.gps_port
    port = _open("gps", "GPS receiver", spec, opener, rep)
    if port is None:
        rep.add("time", PROBLEM, "no GPS: no time source (the capture needs GPS time)")
        return
    opened = iter([port])
    link = Link("gps", lambda: next(opened, None) or opener(spec.url, spec.baudrate), clock)
    gps = GpsReceiver(link, config.gps, clock)
    t_end = clock.now() + listen_s
    stamp = None
    try:
        while clock.now() < t_end:
            gps.poll()
            if gps.fix and gps.model.pps_ok and gps.stamp(clock.now()) is not None \
                    and len(gps.model.pairs) >= 3:
                break
            clock.sleep(config.poll_s)
        gps.poll()
        m = gps.model
        stamp = gps.stamp(clock.now())
        errors = m.errors["bad_sentence"] + m.reader.stats.get("partial", 0)
        valid = (m.date is not None or m.epoch is not None or m.last_valid > -math.inf
                 or m.sats_used is not None)
        if not valid and not m.fix:
            garbage = m.reader.stats.get("garbage_bytes", 0) + errors
            rep.add("gps", PROBLEM,
                    f"the GPS receiver on {spec.url} sent no valid NMEA in {listen_s:g} s"
                    + (f" (only garbage: {garbage} bad bytes or lines; wrong baud rate? "
                       f"configured {spec.baudrate})" if garbage else
                       ": is it powered, and is this its port?"))
        else:
            rep.add("gps", OK, f"the GPS receiver on {spec.url} answers"
                               + (f" ({errors} bad NMEA lines dropped)" if errors else ""))
        if m.fix:
            sats = f", {m.sats_used} satellites" if m.sats_used else ""
            rep.add("gps", OK, f"GPS fix{sats}" + _position_note(m.position, manifest,
                                                                   station))
        elif valid:
            rep.add("gps", PROBLEM, f"no GPS fix after {listen_s:g} s: put the antenna under "
                                    "open sky and wait; the capture waits at most "
                                    f"{config.fix_wait_s:g} s for a fix before the first "
                                    "frame, and frames without a fix are flagged")
        if stamp is None:
            rep.add("time", PROBLEM, "no GPS time: frames cannot be time-tagged")
        elif stamp.source == "GPS-PPS" and m.fix:
            off = stamp.utc - clock.now()
            rep.add("time", OK, f"time from GPS PPS on {config.gps.pps_line}, +-"
                                f"{stamp.unc_s * 1000:.1f} ms (the laptop clock is "
                                f"{off:+.2f} s off: no matter, frames use GPS time)")
        elif config.gps.pps_line is None:
            rep.add("time", WARN, f"no PPS wired (pps_line = \"none\"): time from NMEA only, "
                                  f"+-{config.gps.nmea_unc_s:g} s: ranges will be poor; wire "
                                  "the receiver's PPS to DCD or CTS")
        else:
            rep.add("time", PROBLEM,
                    f"no PPS edges on {config.gps.pps_line}: time from NMEA only, +-"
                    f"{stamp.unc_s:.2f} s (a satellite moves kilometres in that time): check "
                    "the PPS wire and pps_line/pps_polarity in the config")
    except PortError as exc:
        rep.add("gps", PROBLEM, f"the GPS receiver on {spec.url} failed while read ({exc})")
    finally:
        gps.close()


def _position_note(position, manifest, station) -> str:
    if position is None or manifest is None or station is None:
        return ""
    try:
        st = manifest.station(station)
    except KeyError:
        return ""
    from geometry import geodetic_to_itrs_km

    lat, lon, h = position
    a = geodetic_to_itrs_km(lat, lon, st.height_m if h is None else h)
    b = geodetic_to_itrs_km(st.lat_deg, st.lon_deg, st.height_m)
    d = float(sum((x - y) ** 2 for x, y in zip(a, b, strict=True)) ** 0.5) * 1000
    note = f", {d:.0f} m from {station}'s position in the manifest"
    if d > 100:
        note += " (MORE THAN 100 m: is the manifest's position right?)"
    return note


def _check_trigger(config, clock, opener, rep) -> None:
    try:
        port = opener(config.trigger_port.url, config.trigger_port.baudrate,
                      lines=idle_lines(config.trigger))  # opened not firing
    except (OSError, ValueError) as exc:
        rep.add("trigger", PROBLEM, f"cannot open {config.trigger_port.url} ({exc}): is the "
                                    "trigger adapter plugged in, and is this its port?")
        return
    trigger = None
    try:
        trigger = CameraTrigger(port, config.trigger, clock)  # sets both contacts open
        rep.add("trigger", OK, f"trigger adapter on {config.trigger_port.url}: "
                               f"{config.trigger.shutter_line} line set (shutter not fired; "
                               "take a test frame to see the camera answer)")
    except (PortError, OSError, ValueError) as exc:
        rep.add("trigger", PROBLEM, f"the trigger adapter on {config.trigger_port.url} "
                                    f"does not take its lines ({exc})")
    finally:
        with contextlib.suppress(OSError, ValueError, PortError):
            if trigger is not None:
                trigger.close()  # the lines left not firing
            else:
                port.close()


def _check_mount(config, clock, opener, rep) -> None:
    if config.mount_port is None:
        rep.add("mount", OK, "no [mount] in the config: the telescope is pointed by hand")
        return
    port = _open("mount", "mount", config.mount_port, opener, rep)
    if port is None:
        return
    url = config.mount_port.url
    try:
        mount = NexStar(port, clock, config.mount)
        if not mount.echo("k"):
            raise MountError("wrong echo")
        fw = mount.firmware()
        aligned = mount.alignment_complete()
        rep.add("mount", OK, f"the mount on {url} answers (hand controller version "
                             f"{fw.text}; {'precise' if fw.has('precise') else '16-bit'} "
                             "positions)")
        if not fw.has("T"):
            rep.add("mount", WARN, f"hand controller {fw.text} cannot set tracking by serial "
                                   "(1.6+): set the tracking mode on the hand controller")
        if not aligned:
            rep.add("mount", PROBLEM, "the mount reports no alignment: align it on stars "
                                      "before the night, or its gotos miss the regions")
    except (MountError, PortError) as exc:
        rep.add("mount", PROBLEM, f"the mount on {url} does not answer ({exc}): is the hand "
                                  "controller on, past its start-up screens, and the cable "
                                  "in its port?")
    finally:
        with contextlib.suppress(OSError, ValueError, PortError):
            port.close()


