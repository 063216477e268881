"""CLI of the focal calibration (paper Sec. 3.2, eq. 1-3): see, or apply to night.toml.

    skyrange calibrate focal STARS.csv [--side S] [--json] [--plot PATH]
    skyrange calibrate focal --night NIGHT [--station S] [--json] [--plot PATH]
    skyrange calibrate focal --night NIGHT --write-manifest [--station S] [--json]

The first two only read and print (and draw a PNG where ``--plot`` says): from a star table,
or from the calibrate stage's outputs of a night. ``--write-manifest`` brings the ``focal``
stage current (``skyrange run NIGHT --stage focal``: its table and figures, with provenance),
sets each station's camera ``focal_px`` to its joint least-squares value, prints every key of
night.toml it changed (old -> new) and records them in ``NIGHT/manifest_changes.parquet``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, replace
from pathlib import Path

from algorithms.focal import estimate_focal, plot_focal_pairs, plot_station_focal, read_star_table
from schemas import Archive, read_table
from stages.focal import (
    FocalStage,
    NoEstimate,
    figure_title,
    manifest_observers,
    night_focal,
    truth_focal,
)

from ..locks import night_lock
from ..manifest_edits import edit_manifest
from ..runner import check_producers_current, run_stage
from .common import command_group, reports_errors

__all__ = ["register", "cmd_focal", "apply_focal"]

_PLOT_HELP = ("write the pair values and their median as a PNG (like the paper's Fig. 3). "
              "If PATH is an existing directory (or ends with '/'), one PNG per side is "
              "written in it as focal_<side>.png; otherwise PATH is the PNG file itself, which "
              "needs exactly one side (use --side). Without --plot nothing is plotted.")


def _plot_paths(plot: str, sides: list[str], what: str = "the table has",
                option: str = "--side") -> dict[str, Path]:
    target = Path(plot)
    if target.is_dir() or plot.endswith(("/", "\\")):
        return {s: target / f"focal_{s}.png" for s in sides}
    if len(sides) != 1:
        noun = "sides" if option == "--side" else "stations"
        raise ValueError(f"--plot {plot}: {what} {len(sides)} {noun} "
                         f"({', '.join(sides)}); give a directory or choose one with {option}")
    return {sides[0]: target}


@reports_errors
def cmd_focal(args: argparse.Namespace) -> int:
    """Focal length per side from a star table (paper Sec. 3.2, eq. 1-3), or per station from
    the calibrated frames of a night (``--night``); ``--write-manifest`` applies it."""
    if (args.stars is None) == (args.night is None):
        raise ValueError("calibrate focal: give a star table STARS.csv or --night NIGHT "
                         "(not both)")
    if args.night is not None:
        if args.side:
            raise ValueError("--side belongs to a star table; with --night use --station")
        if args.write_manifest:
            if args.plot:
                raise ValueError("--write-manifest takes the focal stage's figures "
                                 "(NIGHT/focal/figures/); --plot is for the read-only mode")
            return _apply_night(args)
        return _focal_night(args)
    if args.station or args.write_manifest:
        raise ValueError("--station and --write-manifest need --night NIGHT")
    stars = read_star_table(args.stars, side=args.side)
    results = {side: estimate_focal(s.ra_rad, s.dec_rad, s.x, s.y) for side, s in stars.items()}
    plots = _plot_paths(args.plot, list(results)) if args.plot else {}
    for side, path in plots.items():
        plot_focal_pairs(results[side].values, results[side].median_px, path,
                         title=f"Focal distances from all star pairs ({side})")
    if args.json:
        print(json.dumps({side: r.summary() for side, r in results.items()}))
        return 0
    for side, r in results.items():
        print(f"{side}: f = {r.median_px:,.2f} px (median of {r.pairs} star pairs)")
        print(f"  mean {r.mean_px:,.2f} px, std {r.std_px:.2f} px, "
              f"3-sigma clipped mean {r.robust_px:,.2f} px")
        if side in plots:
            print(f"  plot: {plots[side]}")
    return 0


# --------------------------------------------------------------------------------------------
# --night: read and print
# --------------------------------------------------------------------------------------------

def _night_tables(archive: Archive, night: str):
    """The calibrate stage's outputs of a night, the reference stars of its calibrated
    regions and the simulator's true focal lengths (if any), as the focal stage reads them."""
    paths = {a: archive.path(a, night=night) for a in ("calibrations", "star_matches")}
    for art, path in paths.items():
        if not path.exists():
            raise ValueError(f"night {night}: no {art} table ({path}); run the calibrate "
                             f"stage first: skyrange run {night} --stage calibrate")
    cal = read_table("calibrations", paths["calibrations"]).to_pandas()
    matches = read_table("star_matches", paths["star_matches"]).to_pandas()
    refs = {}
    for region in sorted(set(cal.loc[cal.status == "ok", "region"].dropna())):
        path = archive.path("reference_stars", night=night, region=region)
        if path.exists():
            refs[region] = read_table("reference_stars", path).to_pandas()
    truth_path = archive.path("truth_frames", night=night)
    truth = truth_focal(read_table("truth_frames", truth_path).to_pandas()
                        if truth_path.exists() else None)
    return cal, matches, refs, truth


def _check_station(manifest, station: str | None) -> None:
    ids = [s.id for s in manifest.stations]
    if station is not None and station not in ids:
        raise ValueError(f"night {manifest.night}: no station {station!r} (stations: "
                         f"{', '.join(ids)})")


def _focal_night(args: argparse.Namespace) -> int:
    """``calibrate focal --night``: each camera's f from the night's calibrated frames,
    printed; nothing of the archive is written."""
    archive = Archive(getattr(args, "archive", None))
    night = args.night
    manifest = archive.manifest(night)
    _check_station(manifest, args.station)
    cal, matches, refs, truth = _night_tables(archive, night)
    results = night_focal(cal, matches, refs, manifest_observers(manifest),
                          station=args.station)
    done = {st: r for st, r in results.items() if not isinstance(r, NoEstimate)}
    if not done:
        raise ValueError(f"night {night}: no calibrated frame with used stars"
                         + (f" for station {args.station}" if args.station else ""))
    plots = (_plot_paths(args.plot, list(done), f"night {night} has", "--station")
             if args.plot else {})
    report = {"night": night, "stations": {}}
    for st, r in results.items():
        entry = {"manifest_px": manifest.station(st).camera.focal_px}
        if isinstance(r, NoEstimate):
            entry.update(status=r.status, reason=r.reason)
        else:
            entry.update(status="ok", **r.summary())
            if st in plots:
                plots[st].parent.mkdir(parents=True, exist_ok=True)
                plot_station_focal(r, plots[st], manifest_px=entry["manifest_px"],
                                   truth_px=truth.get(st), title=figure_title(night, r))
                entry["plot"] = str(plots[st])
        if st in truth:
            entry["truth_px"] = float(truth[st])
        report["stations"][st] = entry
    if args.json:
        print(json.dumps(report))
        return 0
    _print_night_report(report, done)
    if not plots:
        print(f"figures: `skyrange run {night} --stage focal` writes them (with the table, "
              f"and provenance) in {archive.night_dir(night) / 'focal'}/, and the report "
              "shows them; or give --plot PATH")
    return 0


def _rel(value: float, ref: float) -> str:
    return f"{(value / ref - 1.0) * 100:+.4f} %"


def _print_night_report(report: dict, results) -> None:
    print(f"night {report['night']}: focal length from the calibrated frames")
    for st, e in report["stations"].items():
        if st not in results:
            print(f"{st}: no estimate: {e['reason']}")
            continue
        r = results[st]
        ref = e.get("truth_px")
        rel = (lambda v, ref=ref: f" ({_rel(v, ref)} vs truth)") if ref else (lambda v: "")
        print(f"{st}: {r.frames} frames, {r.joint.stars} star measurements")
        print(f"  manifest focal_px      {e['manifest_px']:12,.2f} px")
        print(f"  calibrations made with {r.calibrations_px:12,.2f} px")
        if ref:
            print(f"  simulator truth        {ref:12,.2f} px")
        p, q, j = r.pairs, r.pinhole, r.joint
        print(f"  star pairs, eq. 1-3 ({p.pairs} pairs): median {p.median_px:,.2f}"
              f"{rel(p.median_px)}, mean {p.mean_px:,.2f}, std {p.std_px:.2f}, "
              f"3-sigma clipped mean {p.robust_px:,.2f} px")
        print(f"  pinhole pairs (principal point at the image centre): median "
              f"{q.median_px:,.2f}{rel(q.median_px)}, mean {q.mean_px:,.2f}, std "
              f"{q.std_px:.2f}, clipped mean {q.robust_px:,.2f} px")
        print(f"  joint least squares (f + R per frame): {j.focal_px:,.2f} +/- "
              f"{j.sigma_px:.2f} px{rel(j.focal_px)}; frame-to-frame scatter gives +/- "
              f"{j.frame_scatter_px:.2f} px; rms {j.rms_px:.3f} px, {j.rejected} rejected")
        print(f"  joint vs manifest: {j.focal_px - e['manifest_px']:+,.2f} px "
              f"({_rel(j.focal_px, e['manifest_px'])})")
        if "plot" in e:
            print(f"  plot: {e['plot']}")
        if abs(r.calibrations_px - e["manifest_px"]) > 1e-6 * e["manifest_px"]:
            print("  note: the calibrations were not made with the manifest's focal_px (the "
                  "calibrate stage starts from each frame's FOCALPX header)")


# --------------------------------------------------------------------------------------------
# --night --write-manifest: apply the focal stage's joint values, say and record what changed
# --------------------------------------------------------------------------------------------

def focal_applied(manifest, table, station: str | None = None):
    """``manifest`` with each estimated station's (or only ``station``'s) camera focal_px set
    to the joint least-squares value of the ``focal_stations`` table (to 0.01 px) and marked
    ``focal_calibrated`` (the calibrate stage then keeps it instead of fitting it)."""
    joint = {r.station: r.joint_focal_px for r in table.itertuples(index=False)
             if r.status == "ok" and math.isfinite(r.joint_focal_px)}
    stations = []
    for spec in manifest.stations:
        if spec.id not in joint or station not in (None, spec.id):
            stations.append(spec)
            continue
        camera = replace(spec.camera, focal_px=round(joint[spec.id], 2), focal_calibrated=True)
        stations.append(replace(spec, camera=camera))
    return replace(manifest, stations=tuple(stations))


def apply_focal(archive: Archive, night: str, station: str | None = None, *,
                command: str = "skyrange calibrate focal --write-manifest"):
    """Bring the focal stage current on ``night`` and apply its joint values to night.toml.

    Holds the night's writer lock throughout. Refused (:class:`~pipelines.runner.StaleInput`)
    when the calibrate stage's outputs are older than its inputs (e.g. night.toml changed
    since: run the night first). Returns the focal stage's run result, the changes, the
    change number they were recorded under (None: nothing changed) and the table.
    """
    with night_lock(archive, night, "calibrate focal --write-manifest"):
        manifest = archive.manifest(night)
        _check_station(manifest, station)
        check_producers_current(FocalStage, archive, night, strict=True)
        result = run_stage(FocalStage(), archive, night)
        source = archive.path("focal_stations", night=night)
        table = read_table("focal_stations", source).to_pandas()
        new = focal_applied(manifest, table, station)
        changes, seq = edit_manifest(archive, night, new, command=command, source=source)
    return result, changes, seq, table


def _apply_night(args: argparse.Namespace) -> int:
    archive = Archive(getattr(args, "archive", None))
    night = args.night
    command = f"skyrange calibrate focal --night {night} --write-manifest" + (
        f" --station {args.station}" if args.station else "")
    result, changes, seq, table = apply_focal(archive, night, args.station, command=command)
    log = archive.path("manifest_changes", night=night)
    if args.json:
        print(json.dumps({"night": night, "focal_stage": result.status, "change_seq": seq,
                          "changes": [asdict(c) for c in changes],
                          "recorded": str(log) if seq is not None else None}))
        return 0
    print(f"night {night}: focal stage {result.status} "
          f"({archive.path('focal_stations', night=night)})")
    for w in result.warnings:
        print(f"  warning: {w}")
    for r in table.itertuples(index=False):
        if args.station in (None, r.station):
            what = (f"joint least squares {r.joint_focal_px:,.3f} +/- {r.joint_sigma_px:.3f} px"
                    if r.status == "ok" else f"no estimate ({r.status}): {r.reason}")
            print(f"  {r.station}: {what}")
    if seq is None:
        print("night.toml unchanged: it already holds these values")
        return 0
    for c in changes:
        print(f"night.toml {c.key}: {c.old} -> {c.new}")
    print(f"recorded as change {seq} in {log}")
    print(f"the calibrate stage starts from the manifest's focal_px: the next `skyrange run "
          f"{night}` re-calibrates the night with the new focal lengths")
    return 0


# --------------------------------------------------------------------------------------------
# registration
# --------------------------------------------------------------------------------------------

def register(subparsers) -> None:
    """Add ``calibrate focal`` to a CLI's subparsers."""
    calibrate = command_group(subparsers, "calibrate", "offline calibration of the cameras")
    p = calibrate.add_parser(
        "focal", help="focal length in pixels from reference star pairs (paper Sec. 3.2)",
        description="Focal length per camera side from a star table: the median over all star "
                    "pairs of l / tan(theta) (paper eq. 1-3), with mean, std (ddof=0) and a "
                    "3-sigma clipped mean. The table is the paper's Table 1 layout (ra_h, ra_m, "
                    "ra_s, dec_d, dec_m, dec_s, <side>_x, <side>_y) or ra_deg, dec_deg, x, y. "
                    "With --night NIGHT instead, per station from the used matched stars of "
                    "every calibrated frame of the night (the calibrate stage's outputs): eq. "
                    "1-3 on the star pairs of each frame with the stars' apparent directions "
                    "at mid-exposure, pooled; the same pairs solved for a pinhole camera; and "
                    "a joint least-squares f (one R per frame) on reprojection error, with its "
                    "1-sigma. Both only read and print (PNGs only where --plot says); the "
                    "focal stage (skyrange run NIGHT --stage focal) writes the same per "
                    "station, with figures and provenance, and --write-manifest applies it.")
    p.add_argument("stars", metavar="STARS.csv", nargs="?", help="star table")
    p.add_argument("--side", help="only this side (Table 1 layout), or the name of the single "
                                  "side of a plain table (default: 'default')")
    p.add_argument("--night", metavar="NIGHT",
                   help="refine f from this night's calibrated frames instead of a star table")
    p.add_argument("--station", metavar="S", help="with --night: only this station")
    p.add_argument("--write-manifest", action="store_true",
                   help="with --night: run the focal stage if it is not current, set each "
                        "station's camera focal_px in night.toml to its joint least-squares "
                        "value (rounded to 0.01 px, marked focal_calibrated; written "
                        "atomically), print each key changed (old -> new) and record them in "
                        "NIGHT/manifest_changes.parquet")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object keyed by side: median_px, mean_px, std_px, "
                        "robust_px, pairs (with --night: night, stations -> status, "
                        "manifest_px, calibrations_px, frames, pairs, pinhole_pairs, joint"
                        "[, plot, truth_px]; with --write-manifest: night, focal_stage, "
                        "change_seq, changes -> key, station, old, new, recorded)")
    p.add_argument("--plot", metavar="PATH", help=_PLOT_HELP)
    p.set_defaults(func=cmd_focal)
