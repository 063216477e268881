"""``skyrange capture`` (a station's night, on its devices or on the simulated rig) and
``skyrange rehearse`` (both stations of a night on simulated rigs, each into its own archive,
merged: ready for ``skyrange run``) and ``skyrange merge`` (a station's archive into the
night)."""

from __future__ import annotations

import argparse
import json
import signal
import tempfile
from pathlib import Path

from schemas import Archive, ContractError

__all__ = ["register"]


def _summary_line(station: str, s) -> str:
    return (f"{station}: {s.captured} captured, {s.missed} missed, {s.skipped} skipped, "
            f"{s.unconvertible} unconvertible ({s.reason})")


def _capture(args: argparse.Namespace) -> int:
    from pipelines.capture.clock import SystemClock
    from pipelines.capture.config import read_station_config
    from pipelines.capture.rehearsal import rehearse_station
    from pipelines.capture.session import CaptureSession

    archive = Archive(args.archive)
    if args.simulated_rig:
        tether = Path(args.tether or tempfile.mkdtemp(prefix=f"skyrange-tether-{args.station}-"))
        r = rehearse_station(archive, args.night, args.station, tether, faults=args.faults,
                             seed=args.seed, fmt=args.camera_format, render=not args.no_render)
        print(_summary_line(args.station, r.summary) + f" [simulated rig, tether {tether}]")
        return 0
    if not args.config:
        raise ContractError("capture needs --config STATION.toml (or --simulated-rig)")
    config = read_station_config(args.config)
    session = CaptureSession(archive, args.night, args.station, config, clock=SystemClock())

    def on_sigint(signum, frame):
        if session.stop_requested:
            raise KeyboardInterrupt  # a second Ctrl-C: now
        print("\nstopping after the current frame (Ctrl-C again to abort now)", flush=True)
        session.request_stop()

    previous = signal.signal(signal.SIGINT, on_sigint)
    try:
        summary = session.run()
    finally:
        signal.signal(signal.SIGINT, previous)
    print(_summary_line(args.station, summary))
    return 0


def _rehearse(args: argparse.Namespace) -> int:
    from pipelines.capture.rehearsal import rehearse_night
    from pipelines.simulate import get_scenario

    from .simulate import replace_night

    archive = Archive(args.archive)
    scenario = get_scenario(args.scenario)
    night = args.night or scenario.night
    replace_night(archive, night, args.overwrite)
    r = rehearse_night(archive, night, scenario, seed=args.seed, faults=args.faults,
                       fault_station=args.fault_station, fmt=args.camera_format,
                       station_root=Path(args.station_archives) if args.station_archives
                       else None,
                       rig_options=dict(gps_receiver=args.gps_receiver,
                                        gps_fraction_s=args.gps_fraction))
    ok = all(m.ok for m in r.merges.values())
    if args.json:
        print(json.dumps({k: {"captured": v.summary.captured, "missed": v.summary.missed,
                              "skipped": v.summary.skipped, "reason": v.summary.reason,
                              "merged_frames": r.merges[k].frames(), "merge_ok": r.merges[k].ok}
                          for k, v in r.stations.items()}))
    else:
        for st, run in r.stations.items():
            print(_summary_line(st, run.summary))
        for m in r.merges.values():
            print("\n".join(m.lines()))
        print(f"night {night} rehearsed into {archive.night_dir(night)}: "
              f"skyrange run {night}")
    return 0 if ok else 1


def _merge(args: argparse.Namespace) -> int:
    from pipelines.capture.merge import merge_night

    src = Archive(args.source)
    dest = Archive(args.archive)
    nights = [args.night] if args.night else src.nights()
    if not nights:
        raise ContractError(f"{src.root}: no night to merge (no <night>/night.toml there)")
    ok = True
    out = []
    for night in nights:
        report = merge_night(src, dest, night, dry_run=args.dry_run)
        ok &= report.ok
        if args.json:
            out.append({"night": night, "ok": report.ok, "stations": report.stations,
                        "entries": [vars(e) for e in report.entries]})
        else:
            print("\n".join(report.lines()))
    if args.json:
        print(json.dumps(out, indent=2))
    return 0 if ok else 1


def _check(args: argparse.Namespace) -> int:
    from pipelines.capture.check import check_config_file, check_simulated
    from pipelines.capture.clock import SystemClock

    archive = Archive(args.archive)
    if args.simulated_rig:
        if not (args.night and args.station):
            raise ContractError("check --simulated-rig needs NIGHT and --station")
        report = check_simulated(archive, args.night, args.station, faults=args.faults,
                                 free_mb=args.free_mb, listen_s=args.listen_s)
    else:
        if not args.config:
            raise ContractError("check needs --config STATION.toml (or --simulated-rig)")
        report = check_config_file(args.config, archive=archive, night=args.night,
                                   station=args.station, clock=SystemClock(),
                                   listen_s=args.listen_s, catalog_file=args.catalog)
    if args.json:
        print(json.dumps({"ok": report.ok, "findings": [vars(f) for f in report.findings]},
                         indent=2))
    else:
        print("\n".join(report.lines()))
    return 0 if report.ok else 1


def _register_capture(subparsers) -> None:
    """``skyrange capture``: a station's night on its devices or the simulated rig."""
    p = subparsers.add_parser(
        "capture", help="capture a station's night: GPS-timed triggers, mount, tether folder",
        description="Loads the schedule (the night manifest's, or the config's), slews, waits "
                    "for a GPS fix, triggers on time and writes raw frames and the capture log; "
                    "keeps going through device faults. Ctrl-C stops after the current frame; "
                    "running it again continues the night.")
    p.add_argument("night", metavar="NIGHT")
    p.add_argument("--station", required=True, help="station id of the night manifest")
    p.add_argument("--config", metavar="STATION.toml", help="ports, lines, lag, tether folder")
    p.add_argument("--simulated-rig", action="store_true",
                   help="rehearse on the simulated rig (virtual clock, virtual devices)")
    p.add_argument("--faults", help="simulated rig: faults to inject, e.g. "
                                    "'gps_loss@60+40,nmea_garbage@10+20,missing@3,"
                                    "unplug-gps@100+15,mount_silent@200+30,disk_full@300+999' "
                                    "(seconds from the first slot)")
    p.add_argument("--tether", help="simulated rig: the tether folder (default: a temp dir)")
    p.add_argument("--camera-format", default="jpeg", choices=["jpeg", "fits", "cr2", "jpeg+cr2"],
                   help="simulated rig: what the camera writes")
    p.add_argument("--no-render", action="store_true", help="simulated rig: noise frames only")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_capture)


def _register_rehearse(subparsers) -> None:
    """``skyrange rehearse``: both stations of a night on simulated rigs."""
    p = subparsers.add_parser(
        "rehearse", help="rehearse a night: both stations captured by simulated rigs",
        description="Plans the night with the simulator (manifest, element sets, star catalog), "
                    "then runs the real capture of each station against a simulated rig on a "
                    "virtual clock; the night is then ready for `skyrange run NIGHT`.")
    p.add_argument("night", nargs="?", help="night id (default: the scenario's date)")
    p.add_argument("--scenario", default="small")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--faults", help="faults to inject (see `skyrange capture --help`)")
    p.add_argument("--fault-station", help="inject the faults at this station only")
    # simrig.GPS_RECEIVERS (not imported here: the CLI starts without astropy and OpenCV)
    p.add_argument("--gps-receiver", default="nmea",
                   choices=["nmea", "ubx+nmea", "ubx", "fractional"],
                   help="the simulated GPS receiver: NMEA only; u-blox UBX frames among the "
                        "NMEA; time only in UBX (NEO-M8L); fixes labelled at a fraction of "
                        "the second (see --gps-fraction)")
    p.add_argument("--gps-fraction", type=float, default=0.408, metavar="S",
                   help="where in the second a 'fractional' receiver labels its fixes")
    p.add_argument("--camera-format", default="jpeg", choices=["jpeg", "fits", "jpeg+cr2"])
    p.add_argument("--station-archives", metavar="DIR",
                   help="keep each station's own archive (its laptop's) and tether folder "
                        "under DIR (default: a temporary folder, removed)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing simulated night")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_rehearse)


def _register_check(subparsers) -> None:
    """``skyrange check``: a station before the night."""
    p = subparsers.add_parser(
        "check", help="before a night: config, devices, GPS fix and time, disk, catalog",
        description="Checks a station before the night and says each problem in plain words: "
                    "the configuration is valid and there is a schedule; the GPS, trigger "
                    "adapter and mount answer (the shutter is not fired); GPS fix and time "
                    "source (PPS or NMEA only); disk space for every scheduled frame; the "
                    "star catalog covers each scheduled region. Exit status 1 if anything "
                    "must be fixed.")
    p.add_argument("night", metavar="NIGHT", nargs="?",
                   help="the night (its manifest: station position, schedule, catalog)")
    p.add_argument("--config", metavar="STATION.toml")
    p.add_argument("--station", help="station id (default: the config's)")
    p.add_argument("--catalog", metavar="FILE", help="star catalog to check the regions "
                                                     "against (default: the night's)")
    p.add_argument("--listen-s", type=float, default=5.0,
                   help="how long to listen to the GPS (default 5 s)")
    p.add_argument("--simulated-rig", action="store_true",
                   help="check against the simulated rig (10 min before the first slot)")
    p.add_argument("--faults", help="simulated rig: faults, seconds from the first slot, e.g. "
                                    "'unplug-mount@-900+2000,gps_loss@-900+2000'")
    p.add_argument("--free-mb", type=float, help="simulated rig: the disk's free space")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_check)


def _register_merge(subparsers) -> None:
    """``skyrange merge``: a station's archive into the night."""
    p = subparsers.add_parser(
        "merge", help="merge a station's archive into the night (hashes verified, nothing "
                      "overwritten)",
        description="Copies the night data of SRC_ARCHIVE (raw frames, originals, capture "
                    "logs, element sets, star catalog) into --archive and combines the night "
                    "manifests (stations, regions, schedule). Frames are checked against the "
                    "raw frame contract, originals against the sha256 their frame recorded, "
                    "every copy is hashed again; a file that is already there with other "
                    "content is reported and never overwritten (exit status 1). Stage "
                    "outputs are not merged: run the night afterwards. Each merge is recorded "
                    "in <night>/merge_log.parquet.")
    p.add_argument("source", metavar="SRC_ARCHIVE", help="the station's archive root")
    p.add_argument("--night", help="the night to merge (default: every night of SRC_ARCHIVE)")
    p.add_argument("--dry-run", action="store_true", help="report what would be merged")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_merge)


def register(subparsers) -> None:
    """The station commands, in this order in the help: capture, rehearse, check, merge."""
    _register_capture(subparsers)
    _register_rehearse(subparsers)
    _register_check(subparsers)
    _register_merge(subparsers)
