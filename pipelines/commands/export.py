"""``skyrange export NIGHT --format iod|tdm|oem|tle [--object ID] [--out DIR]``: a night's
tracks and orbits in the formats other tools read (issue 18).

- ``iod``: one file of IOD lines per station (SeeSat-L; angle format 2, epoch 5 = J2000), one
  line per detection, with the frame's TIMEUNC and the direction's sigma;
- ``tdm``: one CCSDS TDM 2.0 (KVN) per track and station: RA/Dec and the triangulated range;
- ``oem``: one CCSDS OEM 2.0 (KVN) per fitted orbit, with its covariance;
- ``tle``: one three-line file of the fitted element sets.

The files go to ``NIGHT/exports/<format>/`` in the archive (the ``export_*`` artifact types),
each written atomically, the night's writer lock held; ``--out DIR`` writes the same files into
DIR instead. Re-exporting every object replaces the per-track files of tracks that are gone.
"""

from __future__ import annotations

import argparse
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
from astropy.time import Time

from algorithms.exports import international_designator, iod_lines, oem_kvn, tdm_kvn, tle_text
from algorithms.orbits import force_model, propagate
from schemas import Archive, write_artifact

from ..export_inputs import (
    frame_facts,
    international_designators,
    orbits_config,
    read_orbits,
    read_tracks,
    station_observations,
    track_exptime_s,
    track_times,
)
from ..locks import night_lock
from .common import reports_errors

__all__ = ["register", "cmd_export", "export_files", "FORMATS", "UNASSIGNED_STATION"]

FORMATS = ("iod", "tdm", "oem", "tle")

#: What a TDM's time tags are (the detections' t_obs, issue 18).
_TIME_TAGS = ("time tags: the time each position refers to, the middle of the exposure for a "
              "whole streak, the middle of the part measured for a streak cut by the frame's "
              "edge or a star")

#: The IOD station number of a station whose manifest entry has no ``cospar_id`` (warned).
UNASSIGNED_STATION = 9999


def _name(track) -> str:
    """The object's name in an OEM and a TLE file: its catalog number, or "UCT <number>" for
    an uncorrelated track (its own number, from 90000 up)."""
    return str(track.object_id) if track.correlated else f"UCT {track.object_id}"


def _iod(archive, night, manifest, tracks, scope, warn):
    obs = station_observations(archive, night, manifest, tracks)
    facts = frame_facts(archive, night, obs)
    obs["time_unc_s"] = [facts[k].time_unc_s for k in zip(obs.station, obs.frame, strict=True)]
    lines1 = international_designators(archive, night)
    obs["intl_designator"] = [international_designator(lines1.get(o)) for o in obs.object_id]
    if obs.time_unc_s.isna().any():
        warn(f"{int(obs.time_unc_s.isna().sum())} observations' frames are not in the archive: "
             "their IOD time uncertainty (columns 42-43) is left blank")
    files = []
    for st in manifest.stations:
        mine = obs[obs.station == st.id]
        bad = mine.ra_deg.isna() | mine.dec_deg.isna()
        if bad.any():
            warn(f"{st.id}: {int(bad.sum())} detections without a measured direction skipped")
        if mine[~bad].empty:
            continue
        number = st.cospar_id
        if number is None:
            number = UNASSIGNED_STATION
            warn(f"station {st.id} has no cospar_id in night.toml: its IOD lines carry station "
                 f"number {UNASSIGNED_STATION}; add `cospar_id = NNNN` (its COSPAR station "
                 "number) to its [[stations]] entry")
        files.append(("export_iod", {"station": st.id, "object": scope},
                      iod_lines(mine[~bad], station_number=number)))
    return files


def _tdm(archive, night, manifest, tracks, scope, warn, created):
    obs = station_observations(archive, night, manifest, tracks)
    facts = frame_facts(archive, night, obs)
    files = []
    for track in tracks.itertuples(index=False):
        for st in manifest.stations:
            mine = obs[(obs.track_id == track.track_id) & (obs.station == st.id)]
            mine = mine[mine.ra_deg.notna() & mine.dec_deg.notna()]
            if mine.empty:
                continue
            exptime = track_exptime_s(manifest, track, [facts[st.id, f].exptime_s
                                                        for f in mine.frame])
            if exptime is None:
                warn(f"track {track.track_id}: no exposure time in the schedule or the frames: "
                     "its TDM has no INTEGRATION_INTERVAL")
            text = tdm_kvn(mine, track_id=track.track_id, station=st.id,
                           object_id=str(track.object_id), exptime_s=exptime,
                           creation_utc=created,
                           comments=(f"skyrange night {night}, track {track.track_id} from "
                                     f"station {st.id}", _TIME_TAGS))
            files.append(("export_tdm", {"station": st.id, "track": track.track_id}, text))
    return files


def _oem_object_id(line1: str, number: str) -> str:
    """CCSDS OBJECT_ID: the international designator as YYYY-NNNP (CCSDS 502.0-B-2, 3.2.3)
    where the element set has one, else the catalog number."""
    intl = international_designator(line1).replace(" ", "")
    if len(intl) < 6 or not intl[:5].isdigit():
        return number
    year = int(intl[:2])
    return f"{1900 + year if year >= 57 else 2000 + year}-{intl[2:5]}{intl[5:]}"


def _oem(archive, night, manifest, tracks, scope, warn, created):
    """One OEM per fitted orbit: its states at the track's detection times (t_obs; the fit's
    force model, :func:`algorithms.orbits.propagate`) and its covariance at the fit's epoch."""
    orbits = read_orbits(archive, night, tracks)
    by_track = {t.track_id: t for t in tracks.itertuples(index=False)}
    times, cfg = track_times(archive, night), orbits_config(archive, night)
    files = []
    for o in orbits.itertuples(index=False):
        track = by_track[o.track_id]
        epoch = Time(pd.Timestamp(o.epoch).tz_convert(None).to_datetime64(), scale="utc")
        when = times.get(o.track_id, pd.DatetimeIndex([o.epoch]))
        t_s = (Time(when.tz_convert(None).to_numpy("datetime64[ns]"), scale="utc")
               - epoch).to_value("s")
        state0 = np.array([o.x_km, o.y_km, o.z_km, o.vx_km_s, o.vy_km_s, o.vz_km_s], float)
        states = propagate(state0, t_s, force_model(cfg, epoch, float(t_s.min()),
                                                    float(t_s.max())))
        text = oem_kvn(list(when), states, np.asarray(o.covariance, float),
                       covariance_epoch=o.epoch, object_name=_name(track),
                       object_id=_oem_object_id(o.tle_line1, str(o.object_id)),
                       creation_utc=created,
                       comments=(f"skyrange night {night}, track {o.track_id}: the orbit "
                                 f"fitted to its {o.n_obs} observations (angles from both "
                                 "stations and triangulated ranges), at its detections' times; "
                                 "the covariance at the fit's epoch",))
        files.append(("export_oem", {"track": o.track_id}, text))
    return files


def _tle(archive, night, manifest, tracks, scope, warn, created):
    orbits = read_orbits(archive, night, tracks)
    names = {t.track_id: _name(t) for t in tracks.itertuples(index=False)}
    sets = pd.DataFrame({"name": [names[t] for t in orbits.track_id],
                         "tle_line1": orbits.tle_line1, "tle_line2": orbits.tle_line2})
    return [("export_tle", {"object": scope}, tle_text(sets))]


def export_files(archive: Archive, night: str, fmt: str, object_id: str | None = None,
                 created=None) -> tuple[list[tuple[str, dict, str]], list[str]]:
    """The files of one export: (artifact type, data id without the night, text), and the
    warnings. Reads only; :func:`cmd_export` writes."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r}; one of {', '.join(FORMATS)}")
    manifest = archive.manifest(night)
    tracks = read_tracks(archive, night, object_id)
    created = pd.Timestamp.now(tz="UTC") if created is None else created
    warnings: list[str] = []
    scope = "all" if object_id is None else str(object_id)
    make = {"iod": lambda: _iod(archive, night, manifest, tracks, scope, warnings.append),
            "tdm": lambda: _tdm(archive, night, manifest, tracks, scope, warnings.append,
                                created),
            "oem": lambda: _oem(archive, night, manifest, tracks, scope, warnings.append,
                                created),
            "tle": lambda: _tle(archive, night, manifest, tracks, scope, warnings.append,
                                created)}[fmt]
    return make(), warnings


def _write(archive: Archive, night: str, files, out: str | None, replace_stale: bool):
    """Write every file (atomically); return the paths written and the stale ones removed."""
    written, removed = [], []
    for art, ids, text in files:
        path = archive.path(art, night=night, **ids)
        if out is not None:
            path = Path(out) / path.name
        written.append(write_artifact(art, text, path))
    if replace_stale and out is None:
        for art in sorted({a for a, _, _ in files} & {"export_tdm", "export_oem"}):
            for ref in archive.find(art, night=night):
                if ref.path not in written:
                    ref.path.unlink()
                    removed.append(ref.path)
    return written, removed


@reports_errors
def cmd_export(args: argparse.Namespace) -> int:
    """Export a night's tracks or orbits (module docstring); prints each file written."""
    archive = Archive(args.archive)
    night = args.night
    if args.out is not None and Path(args.out).exists() and not Path(args.out).is_dir():
        raise ValueError(f"--out {args.out}: not a directory")

    def run():
        files, warnings = export_files(archive, night, args.format, args.object)
        written, removed = _write(archive, night, files, args.out, args.object is None)
        return files, warnings, written, removed

    if args.out is None:
        with night_lock(archive, night, "export"):
            files, warnings, written, removed = run()
    else:
        files, warnings, written, removed = run()
    for (_, _, text), path in zip(files, written, strict=True):
        n = sum(1 for ln in text.splitlines() if ln.strip())
        print(f"night {night}: wrote {path} ({n} lines)")
    for path in removed:
        print(f"night {night}: removed {path} (its track is no longer in the night's tracks)")
    for w in warnings:
        print(f"night {night}: warning: {w}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="write a night's tracks or orbits as IOD, CCSDS TDM/OEM or TLE files",
        description="Write a night's tracks and orbits in the formats other tools read.\n\n"
                    + __doc__.split("\n\n", 1)[1].replace("``", "'"),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=textwrap.fill(
            "Needs the tracks stage's outputs (all formats), the orbits stage's (oem, tle) and "
            "the detections with their true times (iod, tdm): `skyrange run NIGHT` makes them. "
            "IOD station numbers come from each station's cospar_id in night.toml "
            f"({UNASSIGNED_STATION}, with a warning, where there is none).", 92))
    p.add_argument("night", metavar="NIGHT", help="the night (its folder in the archive)")
    p.add_argument("--format", required=True, choices=FORMATS,
                   help="iod: IOD lines per station; tdm: CCSDS TDM per track and station; "
                        "oem: CCSDS OEM per fitted orbit; tle: the fitted element sets")
    p.add_argument("--object", metavar="ID",
                   help="only this object's tracks (its catalog number, or the 90000+ "
                        "number of an uncorrelated track)")
    p.add_argument("--out", metavar="DIR",
                   help="write the files into DIR (made if missing) instead of "
                        "NIGHT/exports/<format>/ in the archive")
    p.set_defaults(func=cmd_export)
