"""The registered artifact types of a night (DESIGN.md, data flow).

Later stages add theirs here, next to the others, so the whole contract reads in one file.
"""

from __future__ import annotations

import pyarrow as pa

from .artifacts import UTC_TS, ArtifactType, register

__all__ = [
    "NIGHT_MANIFEST", "TLE_FILE", "RAW_FRAME", "CAPTURE_LOG", "STAR_CATALOG", "REFERENCE_STARS",
    "PAIRS", "DETECTIONS", "TRUTH_FRAMES", "TRUTH_OBJECTS",
]

f64, f32, i32, i64 = pa.float64(), pa.float32(), pa.int32(), pa.int64()
s, b = pa.string(), pa.bool_()


def _schema(*fields: tuple) -> pa.Schema:
    return pa.schema([pa.field(n, t, nullable=(len(x) > 0 and x[0])) for n, t, *x in fields])


NIGHT_MANIFEST = register(ArtifactType(
    "night_manifest", "toml", ("night",), "{night}/night.toml",
    "stations with location and camera, regions, schedule, TLE and catalog files"))

TLE_FILE = register(ArtifactType(
    "tle", "text", ("night",), "{night}/tle.txt",
    "two-line element sets used for predictions (and by the simulator)"))

RAW_FRAME = register(ArtifactType(
    "raw_frame", "fits", ("night", "station", "frame"), "{night}/raw/{station}/{frame}.fits",
    "raw grayscale frame in the raw frame contract (DESIGN.md)"))

CAPTURE_LOG = register(ArtifactType(
    "capture_log", "parquet", ("night", "station"), "{night}/raw/{station}/capture.parquet",
    "one row per capture event: trigger, GPS status, faults, missed frames",
    schema=_schema(
        ("seq", i64), ("station", s), ("frame_id", s, True), ("event", s),
        ("trigger_time", UTC_TS, True), ("date_obs", UTC_TS, True), ("exptime_s", f64, True),
        ("time_source", s, True), ("time_unc_s", f64, True), ("gps_fix", b, True),
        ("detail", s, True),
    ),
    sort_by=("seq",)))

STAR_CATALOG = register(ArtifactType(
    "star_catalog", "parquet", ("night",), "{night}/stars.parquet",
    "local star catalog file for the night (the simulator's, or an imported extract)",
    schema=_schema(
        ("star_id", i64), ("ra_deg", f64), ("dec_deg", f64), ("mag", f32),
        ("pm_ra_cosdec_mas_yr", f32, True), ("pm_dec_mas_yr", f32, True),
        ("epoch_jyear", f64), ("catalog", s),
    ),
    sort_by=()))

REFERENCE_STARS = register(ArtifactType(
    "reference_stars", "parquet", ("night", "region"), "{night}/catalog/{region}.parquet",
    "reference stars of a sky region (Sec. 4.2), crowded stars removed",
    schema=_schema(
        ("star_id", i64), ("ra_deg", f64), ("dec_deg", f64), ("mag", f32),
        ("catalog", s), ("epoch_jyear", f64),
    ),
    sort_by=("star_id",)))

PAIRS = register(ArtifactType(
    "pairs", "parquet", ("night",), "{night}/pair/pairs.parquet",
    "stereo pairs matched by mid-exposure time, and unpaired frames with the reason",
    schema=_schema(
        ("pair_id", s), ("region", s, True), ("t_mid", UTC_TS, True),
        ("left_station", s), ("right_station", s),
        ("left_frame", s, True), ("right_frame", s, True), ("dt_s", f64, True),
        ("status", s), ("reason", s, True),
    ),
    sort_by=("pair_id",)))

DETECTIONS = register(ArtifactType(
    "detections", "parquet", ("night",), "{night}/triangulate/detections.parquet",
    "validated stereo detections: ECEF position and ranges (DESIGN.md detections contract)",
    schema=_schema(
        ("night", s), ("pair_id", s), ("t_mid", UTC_TS), ("left_frame", s), ("right_frame", s),
        ("x_left", f64), ("y_left", f64), ("x_right", f64), ("y_right", f64),
        ("x_ecef_km", f64), ("y_ecef_km", f64), ("z_ecef_km", f64),
        ("range_left_km", f64), ("range_right_km", f64), ("epipolar_dist_px", f64),
        ("sigma_range_km", f64), ("object_id", s, True),
    ),
    sort_by=("pair_id", "x_left", "y_left")))

_R = tuple((f"r{i}{j}", f64) for i in (1, 2, 3) for j in (1, 2, 3))

TRUTH_FRAMES = register(ArtifactType(
    "truth_frames", "parquet", ("night",), "{night}/truth/frames.parquet",
    "simulator ground truth per frame: the true camera (R, f, principal point) and pointing",
    schema=_schema(
        ("frame_id", s), ("station", s), ("region", s), ("t_mid", UTC_TS),
        *_R, ("focal_px", f64), ("xc_px", f64), ("yc_px", f64), ("mirrored", b),
        ("clock_offset_s", f64), ("cloud", b),
    ),
    sort_by=("frame_id",)))

TRUTH_OBJECTS = register(ArtifactType(
    "truth_objects", "parquet", ("night",), "{night}/truth/objects.parquet",
    "simulator ground truth per pair and object: ECEF position, ranges, streak endpoints",
    schema=_schema(
        ("pair_id", s), ("object_id", s), ("name", s), ("orbit_class", s), ("t_mid", UTC_TS),
        ("x_ecef_km", f64), ("y_ecef_km", f64), ("z_ecef_km", f64),
        ("x_ecef_lt_km", f64), ("y_ecef_lt_km", f64), ("z_ecef_lt_km", f64),
        ("range_left_km", f64), ("range_right_km", f64),
        ("left_x0", f64), ("left_y0", f64), ("left_x1", f64), ("left_y1", f64),
        ("right_x0", f64), ("right_y0", f64), ("right_x1", f64), ("right_y1", f64),
        ("left_xc", f64), ("left_yc", f64), ("right_xc", f64), ("right_yc", f64),
        ("visible_left", b), ("visible_right", b), ("brightness_dnu", f64),
    ),
    sort_by=("pair_id", "object_id")))
