"""``skyrange capture`` (a station's night, on its devices or on the simulated rig) and
``skyrange rehearse`` (both stations of a night on simulated rigs, ready for ``skyrange run``)."""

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
        if session._stop:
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
    from pipelines.capture.rehearsal import prepare_night, rehearse_station
    from pipelines.simulate import get_scenario

    from .simulate import replace_night

    archive = Archive(args.archive)
    scenario = get_scenario(args.scenario)
    night = args.night or scenario.night
    replace_night(archive, night, args.overwrite)
    manifest = prepare_night(archive, night, scenario, seed=args.seed)
    out = {}
    with tempfile.TemporaryDirectory(prefix="skyrange-tether-") as tmp:
        for i, st in enumerate(manifest.stations):
            faults = args.faults if (args.faults and (args.fault_station in (None, st.id))) \
                else None
            r = rehearse_station(archive, night, st.id, Path(tmp) / st.id, faults=faults,
                                 seed=args.seed * 10 + i, fmt=args.camera_format)
            out[st.id] = r.summary
            if not args.json:
                print(_summary_line(st.id, r.summary))
    if args.json:
        print(json.dumps({k: {"captured": v.captured, "missed": v.missed, "skipped": v.skipped,
                              "reason": v.reason} for k, v in out.items()}))
    else:
        print(f"night {night} rehearsed into {archive.night_dir(night)}: "
              f"skyrange run {night}")
    return 0


def register(subparsers) -> None:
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
    p.add_argument("--camera-format", default="jpeg", choices=["jpeg", "fits", "jpeg+cr2"])
    p.add_argument("--overwrite", action="store_true", help="replace an existing simulated night")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_rehearse)
