"""The capture session on the simulated rig (pipelines.capture.session + simrig): each fault is
survived with its capture-log entry, no frame is lost or corrupted, and time tags are photon
times within 1 ms of the truth."""

from __future__ import annotations

import errno

import numpy as np
import pytest
from astropy.time import Time

from pipelines.capture import exposure as exposure_mod
from pipelines.capture.gps import GpsConfig
from pipelines.capture.rehearsal import rehearse_station
from pipelines.capture.trigger import TriggerConfig
from schemas import (
    Archive,
    CameraSpec,
    NightManifest,
    RegionSpec,
    ScheduleEntry,
    StationSpec,
    read_raw_frame,
    read_table,
    write_manifest,
)

T0 = Time("2012-10-22T22:21:00", scale="utc").unix  # the first slot
LAG = 0.08


def make_night(tmp_path, minutes=1.0, regions=1) -> tuple[Archive, str]:
    arch = Archive(tmp_path / "archive")
    cam = CameraSpec(instrume="Canon EOS 50D", telescop="C6-NGT", width_px=64, height_px=48,
                     focal_px=79800.0, shutter_lag_s=LAG)
    end = Time(T0 + 60 * minutes, format="unix").isot[:19]
    regs = (RegionSpec("SAO54449", 16.9, 30.5), RegionSpec("SAO37985", 35.5, 46.0))[:regions]
    sched = tuple(ScheduleEntry(r.id, Time(T0 + i * 60 * minutes, format="unix").isot[:19],
                                Time(T0 + (i + 1) * 60 * minutes, format="unix").isot[:19])
                  for i, r in enumerate(regs)) if regions > 1 else (
        ScheduleEntry("SAO54449", "2012-10-22T22:21:00", end),)
    m = NightManifest(
        night="2012-10-22",
        stations=(StationSpec("feleacu", 46.7101389, 23.5935389, 743.0, "left", cam),
                  StationSpec("marisel", 46.6762117, 23.1191400, 1130.0, "right", cam)),
        regions=regs, schedule=sched)
    write_manifest(arch.path("night_manifest", night=m.night), m)
    return arch, m.night


def capture(tmp_path, faults=None, *, minutes=1.0, regions=1, arch_night=None, **kw):
    arch, night = arch_night or make_night(tmp_path, minutes, regions)
    r = rehearse_station(arch, night, "feleacu", tmp_path / "tether", faults=faults,
                         render=False, **kw)
    rows = read_table("capture_log", arch.path("capture_log", night=night,
                                               station="feleacu")).to_pylist()
    return arch, night, r, rows


def events(rows, kind):
    return [r for r in rows if r["event"] == kind]


def frames(arch, night):
    return [read_raw_frame(ref.path) for ref in arch.find("raw_frame", night=night,
                                                          station="feleacu")]


def photon_errors(arch, night, r):
    """DATE-OBS minus the true shutter opening, per captured frame (s)."""
    truth = {e["file"]: e["open_utc"] for e in r.rig.camera.exposures if e["file"]}
    errs = []
    for ref in arch.find("raw_frame", night=night, station="feleacu"):
        from astropy.io import fits

        with fits.open(ref.path) as hdul:
            orig = hdul[-1].header["ORIGFILE"]
        _, h = read_raw_frame(ref.path)
        errs.append(h.date_obs.unix - truth[orig])
    return np.array(errs)


def test_a_clean_night_captures_every_slot_in_the_raw_frame_contract(tmp_path):
    arch, night, r, rows = capture(tmp_path)
    assert r.summary.captured == 7 and r.summary.missed == 0 and r.summary.skipped == 0
    got = frames(arch, night)
    assert [h.frame_id for _, h in got] == [f"feleacu-{n:05d}" for n in range(1, 8)]
    for img, h in got:
        assert img.shape == (48, 64) and img.dtype == np.uint8
        assert h.time_source == "GPS-PPS" and h.time_unc_s < 0.0011 and h.region == "SAO54449"
    kinds = [x["event"] for x in rows]
    assert kinds[0] == "session_start" and kinds[-1] == "session_end"
    assert {"gps_fix", "pps_ok", "slew"} <= set(kinds)
    originals = sorted(p.name for p in (arch.night_dir(night) / "raw" / "feleacu"
                                        / "original").iterdir())
    assert originals == [f"feleacu-{n:05d}.jpg" for n in range(1, 8)]


def test_date_obs_is_the_photon_time_within_1_ms_of_the_simulated_shutter(tmp_path):
    arch, night, r, rows = capture(tmp_path, minutes=3.0)
    errs = photon_errors(arch, night, r)
    assert len(errs) == 22
    assert np.max(np.abs(errs)) < 0.001
    # and the shutter opened on the schedule, not LAG later: the trigger went out early
    opens = np.array([e["open_utc"] for e in r.rig.camera.exposures])
    assert np.max(np.abs(opens - (T0 + 8.0 * np.arange(22)))) < 0.001
    cap = events(rows, "captured")[0]
    assert (cap["date_obs"] - cap["trigger_time"]).total_seconds() == pytest.approx(LAG, abs=1e-6)


def test_without_pps_time_is_gps_nmea_with_its_true_uncertainty(tmp_path):
    gps = GpsConfig(pps_line=None)
    arch, night, r, rows = capture(tmp_path, rig_options={"gps": gps})
    errs = photon_errors(arch, night, r)
    for _, h in frames(arch, night):
        assert h.time_source == "GPS-NMEA" and h.time_unc_s >= 0.3
    assert np.max(np.abs(errs)) < 0.35


def test_gps_lost_flags_frames_and_holds_the_time_over(tmp_path):
    arch, night, r, rows = capture(tmp_path, "gps_loss@10+30", minutes=1.5)
    assert events(rows, "gps_lost") and events(rows, "pps_lost")
    assert len(events(rows, "gps_fix")) == 2  # at the start and after the loss
    caps = events(rows, "captured")
    assert len(caps) == r.summary.captured == 11
    flagged = [c for c in caps if not c["gps_fix"]]
    assert 2 <= len(flagged) <= 4
    assert all(c["time_unc_s"] > 0.001 for c in flagged)  # degraded: drift since the loss
    assert np.max(np.abs(photon_errors(arch, night, r))) < 0.001


def test_garbage_nmea_is_logged_and_changes_nothing_else(tmp_path):
    arch, night, r, rows = capture(tmp_path, "nmea_garbage@-20+80")
    assert events(rows, "nmea_errors")
    assert r.summary.captured == 7 and not events(rows, "gps_lost")
    assert np.max(np.abs(photon_errors(arch, night, r))) < 0.001


def test_a_silent_mount_is_logged_frames_go_on_and_the_goto_is_redone(tmp_path):
    arch, night, r, rows = capture(tmp_path, "mount_silent@-40+25", minutes=1.5)
    kinds = [x["event"] for x in rows]
    assert kinds.index("mount_silent") < kinds.index("mount_back") < kinds.index("slew")
    assert events(rows, "slew_failed")
    assert r.summary.captured + r.summary.skipped == 11 and r.summary.missed == 0


def test_a_frame_that_never_arrives_is_missed_and_the_next_keeps_its_own_file(tmp_path):
    arch, night, r, rows = capture(tmp_path, "missing@3")
    missed = events(rows, "missed")
    assert [m["frame_id"] for m in missed] == ["feleacu-00003"]
    assert missed[0]["trigger_time"] is not None
    from astropy.io import fits

    for ref in arch.find("raw_frame", night=night, station="feleacu"):
        with fits.open(ref.path) as hdul:
            n = int(ref["frame"][-5:])
            assert hdul[-1].header["ORIGFILE"] == f"IMG_{n:04d}.JPG"  # frame n is exposure n


def test_an_unplugged_gps_and_trigger_are_reopened_with_backoff(tmp_path):
    arch, night, r, rows = capture(tmp_path, "unplug-gps@10+6,unplug-trigger@30+10")
    lost = [x["detail"].split(":")[0] for x in events(rows, "device_lost")]
    back = [x["detail"].split(":")[0] for x in events(rows, "device_back")]
    assert lost == ["gps", "trigger"] and back == ["gps", "trigger"]
    skipped = events(rows, "skipped")
    assert skipped and all("trigger adapter" in s["detail"] for s in skipped)
    assert r.summary.captured + len(skipped) == 7 and r.summary.missed == 0
    assert r.rig.bus.opens["gps"] >= 2


def test_a_nearly_full_disk_stops_before_writing(tmp_path):
    arch, night, r, rows = capture(tmp_path, "disk_full@20+999")
    assert r.summary.reason == "disk full"
    full = events(rows, "disk_full")
    assert len(full) == 1 and "stopped before writing" in full[0]["detail"]
    # the frame exposed when the disk filled stays in the tether folder, and the log says so
    assert "feleacu-00003 (IMG_0003.JPG) is left in the tether folder" in full[0]["detail"]
    assert (tmp_path / "tether" / "IMG_0003.JPG").exists()
    assert rows[-1]["event"] == "session_end" and "disk full" in rows[-1]["detail"]
    assert len(frames(arch, night)) == r.summary.captured == 2
    raw = arch.night_dir(night) / "raw" / "feleacu"
    assert not list(raw.rglob("*.tmp"))


def test_a_write_that_hits_enospc_stops_cleanly(tmp_path, monkeypatch):
    real = exposure_mod.write_raw_frame
    calls = []

    def failing(path, *a, **k):
        calls.append(path)
        if len(calls) == 2:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(path, *a, **k)

    monkeypatch.setattr(exposure_mod, "write_raw_frame", failing)
    arch, night, r, rows = capture(tmp_path)
    assert events(rows, "disk_full")[0]["frame_id"] == "feleacu-00002"
    assert r.summary.reason == "disk full" and len(frames(arch, night)) == 1


def test_ctrl_c_stops_after_the_current_frame_and_a_restart_continues(tmp_path):
    arch_night = make_night(tmp_path, minutes=1.0)
    # Ctrl-C during the exposure of the third frame (slot at 16 s)
    arch, night, r1, rows1 = capture(tmp_path, arch_night=arch_night, stop_after_s=18.0)
    assert r1.summary.captured == 3 and r1.summary.reason == "stopped by the operator"
    assert events(rows1, "stop_requested")
    first = {ref["frame"]: ref.path.read_bytes() for ref in arch.find("raw_frame", night=night)}
    # the restart comes a little later, in the same tether folder
    arch, night, r2, rows2 = capture(tmp_path, arch_night=arch_night, start_utc=T0 + 20.0,
                                     rig_options={"mount_at": (16.9, 30.5)})
    assert r2.summary.frames == ["feleacu-00004", "feleacu-00005", "feleacu-00006"]
    for fid, data in first.items():
        assert arch.path("raw_frame", night=night, station="feleacu",
                         frame=fid).read_bytes() == data
    assert [x["seq"] for x in rows2] == list(range(len(rows2)))
    assert len(events(rows2, "session_start")) == 2


def test_bulb_mode_measures_exptime_from_the_held_line(tmp_path):
    trig = TriggerConfig(shutter_line="RTS", mode="bulb", line_latency_s=0.00035)
    arch, night, r, rows = capture(tmp_path, rig_options={"trigger": trig})
    for _, h in frames(arch, night):
        assert h.exptime_s == pytest.approx(5.0, abs=1e-3)
    assert np.max(np.abs(photon_errors(arch, night, r))) < 0.001


def test_a_cr2_only_camera_is_refused_and_its_originals_kept(tmp_path):
    arch, night, r, rows = capture(tmp_path, fmt="cr2")
    bad = events(rows, "unconvertible")
    assert len(bad) == 7 and "JPEG+RAW" in bad[0]["detail"]
    assert frames(arch, night) == []
    kept = list((arch.night_dir(night) / "raw" / "feleacu" / "original").glob("*.cr2"))
    assert len(kept) == 7


def test_jpeg_plus_raw_converts_the_jpeg_and_keeps_both(tmp_path):
    arch, night, r, rows = capture(tmp_path, fmt="jpeg+cr2")
    assert r.summary.captured == 7 and not events(rows, "stray_file")
    kept = sorted(p.suffix for p in (arch.night_dir(night) / "raw" / "feleacu"
                                     / "original").iterdir())
    assert kept == [".cr2"] * 7 + [".jpg"] * 7


def test_two_regions_slew_between_them(tmp_path):
    arch, night, r, rows = capture(tmp_path, minutes=1.0, regions=2)
    slews = [x["detail"].split(":")[0] for x in events(rows, "slew")]
    assert slews == ["SAO54449", "SAO37985"]
    regions = [h.region for _, h in frames(arch, night)]
    assert regions[0] == "SAO54449" and regions[-1] == "SAO37985"


@pytest.mark.parametrize("family", ["1.6", "2.2", "4.21", "cge-3.02"])
def test_every_hand_controller_family_slews_and_the_night_is_captured(tmp_path, family):
    arch, night, r, rows = capture(tmp_path, rig_options={"hand_controller": family})
    assert not events(rows, "slew_failed") and len(events(rows, "slew")) == 1
    assert r.summary.captured == 7
    (fw,) = events(rows, "mount_firmware")
    assert fw["detail"].startswith("hand controller ")
    assert r.rig.mount.tracking == "eq-north"  # feleacu is north: in each model's numbering
    # the camera looks where the region is (the mount took JNow, the sky is ICRS)
    ra, dec = r.rig.mount.pointing()
    assert abs(ra - 16.9) < 0.1 and abs(dec - 30.5) < 0.1


def test_the_trigger_port_opens_once_before_the_night_and_its_pulse_fires_nothing(tmp_path):
    arch, night, r, rows = capture(tmp_path, rig_options={"open_pulse_s": 0.02,
                                                          "cable_filter_s": 0.03})
    assert r.rig.bus.opens["trigger"] == 1
    kinds = [x["event"] for x in rows]
    assert kinds.index("trigger_ready") < kinds.index("captured")
    assert r.summary.captured == 7 and len(r.rig.camera.exposures) == 7  # none at the open
    assert not events(rows, "stray_file")


def _session_on_rig(tmp_path, trigger):
    from pipelines.capture.clock import VirtualClock
    from pipelines.capture.session import CaptureSession
    from pipelines.capture.simrig import SimRig

    arch, night = make_night(tmp_path)
    station = arch.manifest(night).station("feleacu")
    clock = VirtualClock(T0 - 30.0)
    rig = SimRig(clock, station, tmp_path / "tether", trigger=trigger, lag_s=LAG)
    session = CaptureSession(arch, night, "feleacu", rig.config(), clock=clock,
                             opener=rig.open, disk_usage=rig.disk_usage)
    return clock, rig, session


def test_polarity_clear_a_failed_trigger_port_is_closed_with_its_lines_not_firing(tmp_path):
    from pipelines.capture.ports import PortError

    trig = TriggerConfig(shutter_line="RTS", focus_line="DTR", polarity="clear")
    clock, rig, session = _session_on_rig(tmp_path, trig)
    assert session._get_trigger() is not None
    port = rig.bus.ports["trigger"]
    session.trigger_link.failed(PortError("a glitch"))  # the error path of a frame
    clock.sleep(3.0)
    assert not port.is_open and port.rts is True and port.dtr is True
    assert rig.camera.exposures == [] and not any(c for _, c in rig.camera.contacts)


def test_polarity_clear_a_line_that_fails_mid_exposure_fires_no_second_frame(tmp_path):
    from pipelines.capture.ports import PortError

    trig = TriggerConfig(shutter_line="RTS", polarity="clear")
    clock, rig, session = _session_on_rig(tmp_path, trig)
    trigger = session._get_trigger()
    port = rig.bus.ports["trigger"]
    real = port._set_host_line
    failed = []

    def set_line(name, level):  # the line that ends the exposure fails, once
        if name == "rts" and level and not failed:
            failed.append(1)
            raise PortError("write failed")
        real(name, level)

    port._set_host_line = set_line
    with pytest.raises(PortError) as info:
        trigger.expose(clock.now() + 1.0, 1.0)
    session.trigger_link.failed(info.value)
    clock.sleep(5.0)
    assert port.rts is True and not port.is_open
    assert len(rig.camera.exposures) == 1  # the frame itself, no extra one from the close
