"""The ``calibrate`` stage: star matching (Sec. 4.3-4.4) and rotation calibration (Sec. 4.5).

Reads the night manifest, the raw frames and the reference stars of each region; writes
``calibrations`` (one row per frame, whatever its status) and ``star_matches`` (one row per
calibrated frame and reference star in view). The night is split into runs of consecutive
frames of one station and region (:func:`algorithms.astrometry.calibrate.split_runs`); each run is a
unit of work that starts cold, so the runner can calibrate runs in parallel.

Its connections and Config come first; then the get-run-put wrapper: ``units`` plans the runs
from the frames' headers (:func:`plan_runs`, no I/O); ``run_unit`` gets a run's reference
stars, camera and blind-solve index through the StageIO, and
:func:`algorithms.astrometry.calibrate_run` calibrates its frames, each read as the run comes
to it (a run holds one frame's pixels at a time); the default ``merge`` puts the tables.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from algorithms.astrometry import (
    CALIBRATION_COLUMNS,
    MATCH_COLUMNS,
    BlindSearch,
    CalibrateConfig,
    ReferenceStars,
    calibrate_run,
    result_tables,
    split_runs,
    with_starting_focal,
)
from schemas import FrameError

from .._frames import camera_of, read_view
from ..base import Connection, Stage, register_stage

__all__ = ["CalibrateStage", "CalibrateConfig", "with_starting_focal"]

_INVALID_UNIT = "invalid-frames"
_INDEXES: dict[str, object] = {}  # pattern indexes of this process, by content key


@register_stage
class CalibrateStage(Stage):
    """Matches the reference stars in every frame and calibrates its rotation R (and WCS)."""

    name = "calibrate"
    # 5: frames without REGION in their scheduled region, the sensor view; 6: the search's
    # log contrast in sky-noise units (offset- and sky-invariant); 7: fit_focal 'auto';
    # 8: pointing_crb_arcsec; 9: the blind solve
    version = "9"
    inputs = {
        "manifest": Connection("night_manifest", "the night's stations and regions",
                               prerequisite=True),
        "frames": Connection("raw_frame", "the frames to calibrate"),
        "reference_stars": Connection("reference_stars", "reference stars of each region "
                                                         "(Sec. 4.2)", optional=True),
        "blind_stars": Connection("blind_stars", "the catalog's stars around the night, for "
                                                 "the blind solve", optional=True),
    }
    outputs = {
        "calibrations": Connection("calibrations", "per frame: status, mode, R, f, WCS"),
        "matches": Connection("star_matches", "per frame and star: predicted and refined "
                                              "pixel, flag, used"),
    }
    Config = CalibrateConfig

    unit_kind = "frame"

    def units(self, io):
        runs, invalid = self._plan(io)
        return sorted(runs) + ([_INVALID_UNIT] if invalid else [])

    def unit_items(self, unit, result) -> int:
        """A unit is a run of frames: one calibrations row each."""
        return max(len(result["calibrations"]), 1)

    def unit_cost(self, unit) -> float:
        """Frames in the run (units() has planned them): runs differ by up to ~2x."""
        plan = getattr(self, "_plan_cache", None)
        run = plan[1][0].get(unit) if plan is not None else None
        return float(len(run[1])) if run is not None else 0.0

    def run_unit(self, io, unit):
        runs, invalid = self._plan(io)
        if unit == _INVALID_UNIT:
            return invalid_frame_tables(invalid)
        region, refs = runs[unit]
        # get: the region's stars, the station's camera and blind index; the frames lazily
        stars = None
        found = io.refs("reference_stars", region=region) if region else []
        if found:
            stars = ReferenceStars.from_table(io.read(found[0]))
        station = refs[0]["station"] if refs else None
        camera = camera_of(io, station) if station is not None else None
        settings = self.config.for_camera(camera)
        blind = _blind_search(io, camera) if settings.blind else None
        frames = _frames(io, refs, self.config.focal_source)
        # run
        results = calibrate_run(frames, stars, settings, unit, blind=blind)
        cal, matches = result_tables(results)
        return {"calibrations": cal, "matches": matches}

    def _plan(self, io):
        """The night's runs (:func:`plan_runs`) and invalid frames, from the frames' headers;
        planned once per night by this stage object."""
        plan = getattr(self, "_plan_cache", None)
        if plan is not None and plan[0] == io.night:
            return plan[1]
        rows, invalid = [], []
        manifest = io.manifest
        for ref in io.refs("frames"):
            try:
                h = io.read_header(ref)
            except FrameError as exc:
                invalid.append((ref, str(exc)))
                continue
            # REGION, else the region ingest scheduled for it (night.toml)
            rows.append({"frame_id": h.frame_id, "station": h.station,
                         "region": manifest.region_of(h),
                         "t_mid": pd.Timestamp(h.t_mid.utc.datetime64, tz="UTC"), "ref": ref})
        frames = pd.DataFrame(rows, columns=["frame_id", "station", "region", "t_mid", "ref"])
        plan = (plan_runs(frames, self.config), invalid)
        self._plan_cache = (io.night, plan)
        return plan


def _frames(io, refs, focal_source: str):
    """(header with its starting focal length, sensor view or why unreadable) of each frame
    of a run, read as the run asks for it."""
    manifest = io.manifest
    for ref in refs:
        try:
            view, header = read_view(io, ref)
        except FrameError as exc:
            yield io.read_header(ref), f"unreadable frame: {exc}"
            continue
        yield with_starting_focal(header, manifest, focal_source), view


def plan_runs(frames: pd.DataFrame, config: CalibrateConfig) -> dict[str, tuple]:
    """The night's units: runs of consecutive frames of one station and region
    (:func:`~algorithms.astrometry.split_runs`), cut to ``max_run_frames``; by unit id,
    (region, the frames' refs). ``frames`` has a row per readable frame (``frame_id``,
    ``station``, ``region``, ``t_mid``, ``ref``)."""
    runs = {}
    cap = max(int(config.max_run_frames), 1)
    for whole in split_runs(frames, config.max_gap_s):
        pieces = -(-len(whole) // cap)
        for run in np.array_split(np.asarray(whole), pieces):
            first = frames.iloc[int(run[0])]
            runs[_unit_id(first.station, first.region, first.frame_id)] = (
                first.region, [frames.ref.iloc[int(i)] for i in run])
    return runs


def invalid_frame_tables(invalid: list[tuple]) -> dict[str, pd.DataFrame]:
    """The unit of the frames whose header could not be read: a failed calibrations row each
    (``invalid``: (ref, why) pairs), no star matches."""
    rows = []
    for ref, reason in invalid:
        row = {c: float("nan") for c in CALIBRATION_COLUMNS}
        row.update({"frame_id": ref["frame"], "station": ref["station"],
                    "region": None, "t_mid": pd.NaT, "status": "failed",
                    "reason": reason, "mode": None, "run_id": None, "mirrored": None,
                    "stars_predicted": 0, "stars_matched": 0, "stars_used": 0})
        rows.append(row)
    return {"calibrations": pd.DataFrame(rows, columns=CALIBRATION_COLUMNS),
            "matches": pd.DataFrame(columns=MATCH_COLUMNS)}


def _unit_id(station: str, region: str | None, frame_id: str) -> str:
    return f"{station}.{region or 'no-region'}.{frame_id}"[:128]


def _blind_search(io, camera) -> BlindSearch | None:
    """The night's blind stars and their pattern index for ``camera``'s field (built once per
    process and content: ~0.1-1 s for the stars around a night), or None."""
    from algorithms.astrometry.blind import PatternIndex, build_index, index_key

    refs = io.refs("blind_stars")
    if not refs or camera is None:
        return None
    stars = ReferenceStars.from_table(io.read(refs[0]))
    if len(stars) < 4:
        return None
    fov = (float(np.degrees(camera.width_px / camera.focal_px)),
           float(np.degrees(camera.height_px / camera.focal_px)))
    key = index_key(stars.ra_deg, stars.dec_deg, stars.mag, fov_deg=fov)
    index = _INDEXES.get(key)
    if index is None:
        # kept in the archive's cache: an all-sky index takes ~13 s to build, 0.3 s to load
        path = io.cache_path("pattern-index", key, ".npz")
        try:
            index = (PatternIndex.load(path) if path is not None and path.is_file()
                     and not path.is_symlink() else None)
        except (OSError, ValueError, KeyError) as exc:
            io.log.warning("pattern index %s not used (%s): building it again", path, exc)
            index = None
        if index is None:
            index = build_index(stars.ra_deg, stars.dec_deg, stars.mag, fov_deg=fov)
            if path is not None:
                index.save(path)  # its folder made by the archive (no links on the way)
        if len(_INDEXES) >= 4:
            _INDEXES.pop(next(iter(_INDEXES)))
        _INDEXES[key] = index
    return BlindSearch(stars, index)
