"""The capture session's mount: the NexStar driver per opening of its port, the goto to each
region (waited for, settled, checked against the target), and a silent mount asked again
every ``mount_probe_s`` while the frames go on."""

from __future__ import annotations

import dataclasses
import math

from schemas import RegionSpec

from .nexstar import MountError, NexStar, to_mount_coords
from .ports import PortError

__all__ = ["MountControl"]


class MountControl:
    """The mount part of :class:`~pipelines.capture.session.CaptureSession` (a mixin: it uses
    the session's clock, config, station, slots, links, events and waiting)."""

    def _mount(self) -> NexStar | None:
        """The mount's driver, one per opening of its port (it asks the firmware once)."""
        if self.mount_link is None:
            return None
        port = self.mount_link.port()
        if port is None:
            return None
        if self._nexstar is None or self._nexstar_gen != self.mount_link.generation:
            self._nexstar = NexStar(port, self.clock, self.config.mount)
            self._nexstar_gen = self.mount_link.generation
        return self._nexstar

    def _mount_failed(self, exc: Exception) -> None:
        if isinstance(exc, PortError):
            self.mount_link.failed(exc)
        elif self._mount_ok:
            self._event("mount_silent", f"{exc}; frames go on, the mount is asked again every "
                                        f"{self.config.mount_probe_s:g} s")
        self._mount_ok = False
        self._mount_next_probe = self.clock.now() + self.config.mount_probe_s

    def _maybe_probe_mount(self) -> None:
        if self.mount_link is None or self._mount_ok or self.clock.now() < self._mount_next_probe:
            return
        self._mount_next_probe = self.clock.now() + self.config.mount_probe_s
        mount = self._mount()
        if mount is None:
            return
        try:
            quick = NexStar(mount.port, self.clock,
                            dataclasses.replace(self.config.mount, retries=0))
            if not quick.echo("k"):
                raise MountError("mount: wrong echo")
        except (MountError, PortError) as exc:
            self._mount_failed(exc)
            return
        self._mount_ok = True
        self._event("mount_back", "the mount answers again")
        if self.target_region is not None and self.pointed != self.target_region:
            region = next(s.region for s in self.slots if s.region.id == self.target_region)
            self._point(region, self._utc_now() or 0.0)

    def _point(self, region: RegionSpec, utc: float) -> None:
        """Goto ``region``, wait for the goto to end and the mount to settle, check it."""
        if self.mount_link is None:
            self.pointed = region.id  # a manually pointed telescope
            return
        mount = self._mount()
        if mount is None:
            self._event("slew_failed", f"{region.id}: mount not connected")
            self._mount_ok = False
            return
        c = self.config.mount
        try:
            fw = mount.firmware()
            if not self._firmware_logged:
                self._firmware_logged = True
                self._event("mount_firmware", f"hand controller {fw.text}: "
                            + ("precise" if fw.has("precise") else "16-bit")
                            + " positions, tracking mode "
                            + ("read and set" if fw.has("t") else
                               "set, not read" if fw.has("T") else
                               "not settable (set it on the hand controller)")
                            + f"; goto coordinates {c.epoch}")
            if not mount.alignment_complete():
                self._event("slew_failed", f"{region.id}: the mount reports no alignment; "
                                           "going anyway")
            mode = self.config.tracking or (
                "eq-north" if self.station.lat_deg >= 0 else "eq-south")
            mount.ensure_tracking(mode)
            ra, dec = to_mount_coords(region.ra_deg, region.dec_deg, utc, c.epoch)
            mount.goto_radec(ra, dec)
            t0 = self.clock.now()
            self.pointed = None
            while mount.goto_in_progress():
                if self.clock.now() - t0 > c.goto_timeout_s:
                    mount.cancel_goto()
                    self._event("slew_failed", f"{region.id}: goto did not end in "
                                               f"{c.goto_timeout_s:g} s; cancelled")
                    return
                self._idle_for(0.5)
            self._idle_for(c.settle_s)
            got_ra, got_dec = mount.get_radec()
        except (MountError, PortError) as exc:
            self._mount_failed(exc)
            self._event("slew_failed", f"{region.id}: {exc}")
            return
        if not self._mount_ok:
            self._mount_ok = True
            self._event("mount_back", "the mount answers again")
        from geometry import angular_separation, radec_to_unit

        sep = math.degrees(float(angular_separation(
            radec_to_unit(math.radians(ra), math.radians(dec)),
            radec_to_unit(math.radians(got_ra), math.radians(got_dec)))))
        if sep > c.tolerance_deg:
            self._event("slew_failed", f"{region.id}: the mount reports {got_ra:.3f} "
                                       f"{got_dec:+.3f}, {sep:.2f} deg from the target")
            return
        self.pointed = region.id
        self._event("slew", f"{region.id}: at {got_ra:.4f} {got_dec:+.4f} ({c.epoch}), "
                            f"{sep * 3600:.0f} arcsec from the target, in "
                            f"{self.clock.now() - t0:.0f} s")

