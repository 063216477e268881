"""``skyrange plan NIGHT --tle FILE``: which fields to observe when, for which objects, so that
both stations catch them sunlit in a dark sky; written into the night's night.toml
(``[[regions]]``, ``[[schedule]]``) with the plan's windows, sky chart and record in
``<night>/plan/`` (:mod:`pipelines.plan`)."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from astropy import units as u
from astropy.time import Time

from schemas import Archive, ContractError, NightManifest, read_station_file

__all__ = ["register", "parse_utc"]


def parse_utc(text: str, night: str) -> Time:
    """An ISO time, or ``HH:MM[:SS]`` on the night: from 12:00 the evening's date, before
    12:00 the morning after (``24:00`` is midnight after the evening)."""
    if "T" in text or "-" in text:
        return Time(text, scale="utc")
    parts = [int(p) for p in text.split(":")]
    h, m, s = (parts + [0, 0])[:3]
    day = Time(f"{night}T00:00:00", scale="utc") + (0 if h >= 12 else 1) * u.day
    return day + (h * 3600 + m * 60 + s) * u.s


def _stations(args, archive: Archive) -> tuple[NightManifest | None, NightManifest]:
    """The night's manifest as it is (None for a new night) and with the stations to plan
    for (station files win)."""
    path = archive.path("night_manifest", night=args.night)
    old = archive.manifest(args.night) if path.exists() else None
    files = [read_station_file(p).station for p in args.station or []]
    if files:
        base = old or NightManifest(night=args.night, stations=tuple(files))
        new = dataclasses.replace(base, stations=tuple(files))
    elif old is not None:
        new = old
    else:
        raise ContractError(f"night {args.night} has no night.toml: give the stations with "
                            "--station FILE (one per station, see `skyrange ingest --help`)")
    if len(new.stations) < 2:
        raise ContractError("a stereo plan needs two stations (give --station twice)")
    return old, new


def _conditions(args):
    from pipelines.plan import Conditions

    return Conditions(
        min_elevation_deg=args.min_elevation, max_sun_elevation_deg=args.max_sun,
        min_moon_deg=args.min_moon, min_sunlit=args.min_sunlit, min_track_s=args.min_track,
        edge_margin_px=args.edge_margin, roll_deg=args.roll, min_stars=args.min_stars,
        step_s=args.step, slew_deg_s=args.slew, settle_s=args.settle,
        max_visit_s=args.max_visit, exptime_s=args.exptime, cadence_s=args.cadence,
        std_mag=args.std_mag)


def _run(args: argparse.Namespace) -> int:
    from geometry import read_tles
    from pipelines.plan import (
        apply_plan,
        night_span,
        plan_night,
        plan_survey,
        select_targets,
        sky_chart_png,
        star_counter,
    )

    archive = Archive(args.archive)
    old, manifest = _stations(args, archive)
    cond = _conditions(args)
    errors: list = []
    tles = select_targets(read_tles(args.tle, strict=False, errors=errors), args.targets)
    for err in errors:
        print(f"warning: skipped element set: {err}")
    stations = [manifest.left, manifest.right]
    dark = night_span(args.night, stations, cond.max_sun_elevation_deg)
    start = parse_utc(args.start, args.night) if args.start else dark[0]
    end = parse_utc(args.end, args.night) if args.end else dark[1]
    start = Time(start.utc.isot[:19], scale="utc")  # whole seconds: the schedule's times
    if not end > start:
        raise ContractError(f"--to {end.utc.isot[:19]} is not after --from {start.isot}")
    night_dir = archive.night_dir(args.night) if old is not None else None
    count, catalog = star_counter(manifest, night_dir, cond)
    rows = None
    if args.survey:
        kind, _, dec = args.survey.partition(":")
        plan, rows = plan_survey(tles, stations, start, end, cond, count, kind=kind,
                                 dwell_s=args.dwell, dec_deg=float(dec) if dec else None)
    else:
        fields = manifest.regions if args.keep_regions else ()
        if args.keep_regions and not fields:
            raise ContractError(f"night {args.night}: --keep-regions, but night.toml has no "
                                "regions")
        plan = plan_night(tles, stations, start, end, cond, count, fields=fields)
    new = dataclasses.replace(manifest, regions=plan.regions, schedule=plan.entries)
    summary = _summary(args, plan, catalog, start, end, len(tles), rows)
    if args.dry_run:
        _print(summary, plan, ["dry run: nothing written"], args.json)
        return 0
    title = (f"skyrange plan {args.night}: {start.isot[:16]} to {end.utc.isot[11:16]} UTC, "
             f"{len(plan.windows.object_id.unique())} objects, {len(plan.schedule.visits)} "
             "visits")
    changes = apply_plan(archive, args.night, old, new, tle_path=Path(args.tle),
                         windows=plan.windows,
                         chart_png=sky_chart_png(plan.tracks, plan.schedule, plan.region_ids,
                                                 cond, title),
                         record=summary, force=args.force)
    _print(summary, plan, changes, args.json)
    return 0


def _summary(args, plan, catalog: str, start: Time, end: Time, n_targets: int, rows) -> dict:
    return {"night": args.night, "tle_file": str(args.tle), "targets": args.targets or [],
            "element_sets": n_targets, "from_utc": start.utc.isot[:19],
            "to_utc": end.utc.isot[:19], "catalog": catalog,
            "conditions": dataclasses.asdict(plan.conditions),
            "candidates": plan.n_candidates, "strategy": plan.schedule.strategy,
            "strategies": {s.strategy: {"objects": s.score[0], "object_seconds": s.score[1]}
                           for s in plan.alternatives},
            "objects": int(plan.windows.object_id.nunique()),
            "visits": len(plan.schedule.visits), "reference_stars": plan.stars,
            "regions": [dataclasses.asdict(r) for r in plan.regions],
            "schedule": [dataclasses.asdict(e) for e in plan.entries],
            **({"survey": rows} if rows is not None else {})}


def _print(summary: dict, plan, changes: list[str], as_json: bool) -> None:
    if as_json:
        print(json.dumps(dict(summary, changes=changes), indent=2))
        return
    print(f"night {summary['night']}: {summary['objects']} objects in "
          f"{summary['visits']} visits, {summary['from_utc']} to {summary['to_utc']} UTC "
          f"({summary['element_sets']} element sets, catalog {summary['catalog']})")
    for name, s in summary["strategies"].items():
        mark = "*" if name == summary["strategy"] else " "
        print(f" {mark} {name:15s} {s['objects']:4d} objects, {s['object_seconds']:7.0f} "
              "object-seconds")
    w = plan.windows
    if len(w):
        print(f"  {'visit':>5s} {'object':26s} {'class':5s} {'region':16s} {'start':8s} "
              f"{'end':8s} {'el L':>5s} {'el R':>5s} {'sunlit':>6s} {'range km':>9s} "
              f"{'mag':>5s} brightness")
    for r in w.itertuples(index=False):
        print(f"  {r.visit:5d} {r.name[:26]:26s} {r[3]:5s} {r.region[:16]:16s} "
              f"{r.start_utc[11:]:8s} {r.end_utc[11:]:8s} {r.elevation_left_deg:5.1f} "
              f"{r.elevation_right_deg:5.1f} {r.sunlit:6.2f} {r.range_left_km:9.0f} "
              f"{r.magnitude:5.1f} {r.brightness}")
    for line in changes:
        print(f"changed: {line}")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "plan", help="plan a night: fields, times and targets that both stations catch "
                     "sunlit in a dark sky; writes night.toml's regions and schedule",
        description="From the stations (night.toml, or --station files for a new night) and "
                    "an element-set file (the night's, a public catalog's, or sets fitted to "
                    "earlier detections), finds the windows in which each target is in both "
                    "cameras' fields at once, sunlit (conical shadow with penumbra), above "
                    "--min-elevation at both stations, with the Sun below --max-sun at both, "
                    "at least --min-moon from the Moon, in a field where the catalog stage "
                    "keeps at least --min-stars reference stars, for at least --min-track "
                    "seconds; chooses the visits (slews and settling respected) to catch the "
                    "most targets for the longest, and writes them into night.toml, with the "
                    "windows table, the sky chart and a record in NIGHT/plan/.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("night", metavar="NIGHT", help="night id (YYYY-MM-DD, the evening)")
    p.add_argument("--tle", required=True, metavar="FILE", help="element-set file")
    p.add_argument("--station", action="append", metavar="FILE",
                   help="station file (twice: left and right; default night.toml's stations)")
    p.add_argument("--targets", nargs="+", metavar="CLASS|ID",
                   help="orbit classes (MEO, HEO, GEO, LEO), GNSS, catalog numbers or words "
                        "of the names (MOLNIYA); default every element set")
    p.add_argument("--from", dest="start", metavar="UTC",
                   help="start: ISO time or HH:MM on the night (default: dusk, Sun at "
                        "--max-sun)")
    p.add_argument("--to", dest="end", metavar="UTC", help="end (default: dawn); 24:00 is "
                                                            "midnight")
    p.add_argument("--keep-regions", action="store_true",
                   help="plan in night.toml's regions only (windows of the targets crossing "
                        "them) instead of choosing fields")
    p.add_argument("--survey", metavar="geo|band:DEC",
                   help="survey mode: fields along the GEO belt, or a declination band, "
                        "visited in turn for --dwell seconds each")
    p.add_argument("--dwell", type=float, default=300.0, help="survey: seconds per field")
    p.add_argument("--min-elevation", type=float, default=30.0, help="[deg], both stations")
    p.add_argument("--max-sun", type=float, default=-12.0, help="Sun elevation [deg]")
    p.add_argument("--min-moon", type=float, default=30.0, help="distance from the Moon [deg]")
    p.add_argument("--min-sunlit", type=float, default=0.5,
                   help="fraction of the Sun's disc the object sees (0-1)")
    p.add_argument("--min-track", type=float, default=60.0, help="seconds in both fields")
    p.add_argument("--min-stars", type=int, default=6, help="reference stars in a field")
    p.add_argument("--edge-margin", type=float, default=50.0,
                   help="the track kept this far inside the frame [px]")
    p.add_argument("--roll", type=float, default=0.0,
                   help="camera roll: image up's position angle from north through east "
                        "[deg] (0: long side along RA)")
    p.add_argument("--step", type=float, default=8.0, help="time step of the tracks [s]")
    p.add_argument("--slew", type=float, default=3.0, help="mount slew rate [deg/s]")
    p.add_argument("--settle", type=float, default=30.0,
                   help="after a slew, before the first exposure [s]")
    p.add_argument("--max-visit", type=float, default=1200.0, help="longest visit [s]")
    p.add_argument("--exptime", type=float, default=5.0, help="exposure [s] (paper: 5)")
    p.add_argument("--cadence", type=float, default=8.0, help="exposure cadence [s] (paper: 8)")
    p.add_argument("--std-mag", type=float, default=5.0,
                   help="standard magnitude (1000 km, phase 90 deg) for the brightness "
                        "estimate")
    p.add_argument("--dry-run", action="store_true", help="print the plan, write nothing")
    p.add_argument("--force", action="store_true",
                   help="re-plan a night that already holds frames")
    p.add_argument("--json", action="store_true", help="print the plan record as JSON")
    p.set_defaults(func=_run)
