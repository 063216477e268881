"""A whole simulated station (:class:`SimRig`): the devices on a virtual bus, the faults
scheduled, and the station config that matches the wiring."""

from __future__ import annotations

import shutil
from pathlib import Path

from ..clock import VirtualClock
from ..config import PortSpec, StationConfig
from ..gps import GpsConfig
from ..nexstar import (
    MountConfig,
)
from ..ports import PortError, VirtualBus
from ..tether import TetherConfig
from ..trigger import TriggerConfig
from .camera import SimCamera
from .faults import Faults
from .gps import SimGps
from .mount import SimMount
from .sky import SimSky

__all__ = ["SimRig"]


class SimRig:
    """A whole station: the devices on a virtual bus, faults scheduled, and a matching config.

    Parameters
    ----------
    station : schemas.StationSpec
        From the night manifest (position and camera).
    tether : Path
        The folder the virtual camera writes into.
    hand_controller : str
        The mount's hand-controller family, a key of :data:`HAND_CONTROLLERS` ("1.2", "1.6",
        "2.2", "4.21", "cge-3.02").
    open_pulse_s : float
        > 0: the trigger port opens as on Linux and macOS, RTS and DTR asserted that long
        before the capture's levels apply (0: as on Windows, the levels apply at the open).
    cable_filter_s : float
        The trigger cable passes only closures held this long (see :class:`SimCamera`).
    gps_receiver : str
        The GPS receiver, a key of :data:`GPS_RECEIVERS` ("nmea", "ubx+nmea", "ubx",
        "fractional").
    gps_fraction_s : float
        Where in the second a "fractional" receiver labels its fixes (.41-.997 on real ones).
    download_s : float
        How long the camera takes to finish writing a frame it has begun (a slow USB link:
        seconds).
    """

    def __init__(self, clock: VirtualClock, station, tether: Path, *,
                 faults: Faults | None = None, exptime_s: float = 5.0, lag_s: float = 0.08,
                 trigger: TriggerConfig | None = None, gps: GpsConfig | None = None,
                 sky: SimSky | None = None, fmt: str = "jpeg", seed: int = 0,
                 line_latency_s: tuple[float, float] = (0.0001, 0.0006),
                 mount: bool = True, mount_at: tuple[float, float] | None = None,
                 hand_controller: str = "4.21", open_pulse_s: float = 0.0,
                 cable_filter_s: float = 0.0, gps_receiver: str = "nmea",
                 gps_fraction_s: float = 0.408, download_s: float = 0.2):
        self.clock = clock
        self.faults = faults or Faults()
        self.station = station
        self.tether = Path(tether)
        # the capture's latency calibration: the mean of the rig's USB line latency, as one
        # would measure it on the real adapter (a loop from the shutter line into DCD)
        mean_latency = sum(line_latency_s) / 2
        self.trigger_cfg = trigger or TriggerConfig(shutter_line="RTS", focus_line="DTR",
                                                    line_latency_s=mean_latency)
        self.gps_cfg = gps or GpsConfig(pps_line="DCD", pps_latency_s=mean_latency)
        self.lag_s = lag_s
        self.bus = VirtualBus(clock)
        pps = {"DCD": "cd", "CTS": "cts", None: None}[self.gps_cfg.pps_line]
        self.gps = SimGps(clock, self.faults, station.lat_deg, station.lon_deg,
                          station.height_m, pps_line=pps,
                          pps_active=self.gps_cfg.pps_polarity == "assert", seed=seed,
                          receiver=gps_receiver, label_fraction_s=gps_fraction_s)
        self.mount = SimMount(clock, self.faults, seed=seed + 1,
                              firmware=hand_controller) if mount else None
        if self.mount is not None and mount_at is not None:  # not parked: already pointing
            self.mount.point_at_sky(*mount_at)
        self.camera = SimCamera(clock, self.faults, self.tether, sky, self.mount,
                                self.trigger_cfg, exptime_s=exptime_s, lag_s=lag_s, fmt=fmt,
                                cable_filter_s=cable_filter_s, download_s=download_s)
        self.bus.attach("gps", self.gps, latency_s=line_latency_s, seed=seed + 2)
        self.bus.attach("trigger", self.camera, latency_s=line_latency_s, seed=seed + 3,
                        open_pulse_s=open_pulse_s)
        if self.mount is not None:
            self.bus.attach("mount", self.mount, latency_s=(0.0, 0.0), seed=seed + 4)
        for device, a, b in self.faults.unplug:
            clock.call_at(a, lambda d=device: self.bus.unplug(d))
            clock.call_at(b, lambda d=device: self.bus.plug(d))
        self.gps.start()

    def open(self, url: str, baudrate: int = 9600, lines: dict[str, bool] | None = None):
        """The port factory the capture gets: ``sim:gps``, ``sim:trigger``, ``sim:mount``;
        ``lines``: RTS/DTR as set before opening."""
        if not url.startswith("sim:"):
            raise PortError(f"the simulated rig has no port {url!r}")
        return self.bus.open(url[4:], baudrate, lines=lines)

    def disk_usage(self, path):
        total, used, free = shutil.disk_usage(path)
        if Faults.within(self.faults.disk_full, self.clock.true_time):
            return total, total - 5_000_000, 5_000_000
        return total, used, free

    def config(self, **changes) -> StationConfig:
        """The station config that matches this rig's wiring."""
        kw = dict(
            station=self.station.id, gps_port=PortSpec("sim:gps"), gps=self.gps_cfg,
            trigger_port=PortSpec("sim:trigger"), trigger=self.trigger_cfg,
            tether=TetherConfig(self.tether, timeout_s=10.0, stable_s=0.3, poll_s=0.1),
            mount_port=PortSpec("sim:mount") if self.mount is not None else None,
            mount=MountConfig(), shutter_lag_s=self.lag_s, min_free_mb=50.0, frame_mb=5.0)
        kw.update(changes)
        return StationConfig(**kw)
