"""The registered artifact types of a night (DESIGN.md, data flow).

Later stages add theirs here, next to the others, so the whole contract reads in one file.
"""

from __future__ import annotations

import pyarrow as pa

from .artifacts import UTC_TS, ArtifactType, register

__all__ = [
    "NIGHT_MANIFEST", "TLE_FILE", "RAW_FRAME", "RAW_ORIGINAL", "CAPTURE_LOG", "STAR_CATALOG",
    "REFERENCE_STARS", "PAIRS", "DETECTIONS", "TRUTH_FRAMES", "TRUTH_OBJECTS",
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

RAW_ORIGINAL = register(ArtifactType(
    "raw_original", "binary", ("night", "station", "frame", "ext"),
    "{night}/raw/{station}/original/{frame}.{ext}",
    "the camera's original file of a raw frame (JPEG, CR2, FITS), as it came from the tether "
    "folder; its sha256 is the frame's ORIGSHA (a subfolder: never taken for a raw frame)"))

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

BLIND_STARS = register(ArtifactType(
    "blind_stars", "parquet", ("night",), "{night}/catalog/_blind_stars.parquet",
    "the catalog's stars, any magnitude to a limit, within a wide cap around every region of "
    "the night: what the blind solve (calibrate) hashes into star patterns and refines on "
    "when a frame's pointing guess is degrees off",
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
        # the matched points' 1-sigma shift along the track from the two frames' time
        # uncertainties, apparent rate x hypot(TIMEUNC left, TIMEUNC right) [px] (issue 14);
        # it is in sigma_range_km where the streaks' centroids were matched, not on the axis
        ("sigma_time_px", f64, True),
        # issue 18: what the detection observed, for an orbit fit. t_obs: the time its
        # directions refer to (the frame's mid-exposure: a cut streak's time offset is in
        # sigma_along_arcsec); ra/dec per station: astrometric topocentric direction (light-
        # time position, no aberration, GCRS axes ~ EME2000 to 23 mas) from the camera ray of
        # the matched point (geometry.topocentric); sigma_*_arcsec: 1-sigma per axis of each
        # direction across the streak; sigma_along_arcsec: 1-sigma along the streak (covers a
        # cut streak's offset from t_obs); cut: "edge", "overlap", "star" or null (whole)
        ("t_obs", UTC_TS, True), ("ra_left_deg", f64, True), ("dec_left_deg", f64, True),
        ("ra_right_deg", f64, True), ("dec_right_deg", f64, True),
        ("sigma_left_arcsec", f64, True), ("sigma_right_arcsec", f64, True),
        ("sigma_along_arcsec", f64, True), ("cut", s, True),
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


# --- catalog stage (issue 3) ---

CATALOG_ANSWER = register(ArtifactType(
    "catalog_answer", "parquet", ("night", "region"), "{night}/catalog_cache/{region}.parquet",
    "cached answers of an online star catalog for a region (Sec. 4.2), one block of rows per "
    "query hash, at the catalog's epoch; made by `skyrange catalog fetch`, read offline",
    schema=_schema(
        ("query_hash", s), ("provider", s), ("query", s), ("retrieved_utc", UTC_TS),
        ("n_stars", i64),
        # null star columns: the one row recording an answer without stars
        ("star_id", i64, True), ("ra_deg", f64, True), ("dec_deg", f64, True),
        ("mag", f32, True), ("pm_ra_cosdec_mas_yr", f32, True), ("pm_dec_mas_yr", f32, True),
        ("epoch_jyear", f64, True), ("catalog", s, True),
    ),
    sort_by=("query_hash", "star_id")))

CATALOG_REGIONS = register(ArtifactType(
    "catalog_regions", "parquet", ("night",), "{night}/catalog/_regions.parquet",
    "per sky region of the night: the catalog query made, how many reference stars it gave, "
    "status ('ok', 'too_few_stars', 'no_cached_answer') and the reason",
    schema=_schema(
        ("region", s), ("source", s), ("ra_deg", f64), ("dec_deg", f64),
        ("width_deg", f64), ("height_deg", f64), ("box_width_deg", f64),
        ("box_height_deg", f64), ("epoch_jyear", f64), ("mag_min", f64), ("mag_max", f64),
        ("provider", s), ("catalog_file", s, True), ("catalog_sha256", s, True),
        ("query_hash", s), ("n_queried", i64), ("n_crowded", i64), ("n_stars", i64),
        ("status", s), ("reason", s, True),
    ),
    sort_by=("region",)))

__all__ += ["CATALOG_ANSWER", "CATALOG_REGIONS"]

# --- star matching and rotation calibration (issue 4) ---
# One row per frame in `calibrations` (every frame of the night, whatever its status) and one row
# per frame and reference star predicted in the image in `star_matches`. The TAN WCS of a
# calibrated frame is stored as columns (CTYPE RA---TAN / DEC--TAN, RADESYS ICRS, CUNIT deg):
# CRPIX is 1-based (FITS), CRVAL and CD in degrees; `algorithms.astrometry.wcs.wcs_from_row` turns a
# row into an astropy WCS or a FITS header. A mirror-reversed camera has det R = -1: its
# quaternion is that of the proper rotation diag(-1, 1, 1) @ R.

CALIBRATIONS = register(ArtifactType(
    "calibrations", "parquet", ("night",), "{night}/calibrate/calibrations.parquet",
    "per frame: star-match status and mode, (dx, dy, alpha), R (matrix and quaternion), f, "
    "principal point, stars used, rms residual, TAN WCS; pointing_crb_arcsec: the Cramer-Rao "
    "bound (1 sigma per axis) of the boresight direction given the used stars' centroid "
    "uncertainties, 1 / sqrt(sum 1 / sigma_i^2) in arcsec",
    schema=_schema(
        ("frame_id", s), ("station", s), ("region", s, True), ("t_mid", UTC_TS, True),
        ("status", s), ("reason", s, True), ("mode", s, True), ("run_id", s, True),
        ("dx_px", f64), ("dy_px", f64), ("alpha_deg", f64), ("mirrored", b, True),
        ("score", f64), ("stars_predicted", i32), ("stars_matched", i32), ("stars_used", i32),
        ("rms_px", f64), *_R, ("qx", f64), ("qy", f64), ("qz", f64), ("qw", f64),
        ("focal_px", f64), ("xc_px", f64), ("yc_px", f64),
        ("wcs_crpix1", f64), ("wcs_crpix2", f64), ("wcs_crval1_deg", f64),
        ("wcs_crval2_deg", f64), ("wcs_cd11_deg", f64), ("wcs_cd12_deg", f64),
        ("wcs_cd21_deg", f64), ("wcs_cd22_deg", f64), ("pointing_crb_arcsec", f64, True),
    ),
    sort_by=("station", "frame_id")))

STAR_MATCHES = register(ArtifactType(
    "star_matches", "parquet", ("night",), "{night}/calibrate/star_matches.parquet",
    "per frame and reference star in view: predicted and refined pixel, peak, flag, used in R",
    schema=_schema(
        ("frame_id", s), ("station", s), ("star_id", i64), ("mag", f32),
        ("x_pred_px", f64), ("y_pred_px", f64), ("x_px", f64), ("y_px", f64),
        ("x_fit_px", f64), ("y_fit_px", f64), ("resid_px", f64), ("peak_dnu", f64),
        ("background_dnu", f64), ("flag", s), ("used", b),
    ),
    sort_by=("station", "frame_id", "star_id")))

__all__ += ["CALIBRATIONS", "STAR_MATCHES"]

# --- ingest (issue 6) ---

INGEST_LOG = register(ArtifactType(
    "ingest_log", "parquet", ("night",), "{night}/ingest/ingest_log.parquet",
    "every file an ingest looked at: ingested, invalid or duplicate, with every reason (one "
    "a line); how "
    "an ingested file reached the contract (kind: contract = copied byte for byte, mapped = "
    "a capture program's FITS rewritten to the contract, camera = a camera file decoded), the "
    "region it was assigned (night.toml's schedule holds the assignment) and notes",
    schema=_schema(
        ("source_path", s), ("sha256", s, True), ("station", s, True), ("frame_id", s, True),
        ("status", s), ("reason", s, True), ("kind", s, True), ("region", s, True),
        ("date_obs", s, True), ("notes", s, True),
    ),
    sort_by=("source_path",)))

# --- differencing (issue 5) ---
# One row per candidate blob per side of a pair in `candidates`; one row per pair in
# `difference_pairs` (every pair of the night, whatever its status). Pixel coordinates are those
# of the candidate's own frame (side "left": the left frame). The elongation axis is the blob's
# principal axis: angle from +x toward +y, endpoints where the axis leaves the blob. x_px, y_px:
# centroid of the detected part (the midpoint of the endpoints, on the axis through the pixels'
# mean: holes cut into a streak do not pull it along); xw_px, yw_px: intensity-weighted mean.
# tentative: the blob holds pixels that the saturated-star artifact filter would have dropped
# (a streak part pointing at a saturated star's core, like a spike or a bleed trail); a
# consumer takes it only when the other image confirms it (triangulate: matched to a
# non-tentative blob, never tentative with tentative).

CANDIDATES = register(ArtifactType(
    "candidates", "parquet", ("night",), "{night}/difference/candidates.parquet",
    "candidate satellite blobs of each side of each pair (Sec. 5, eq. 15-21)",
    schema=_schema(
        ("pair_id", s), ("side", s), ("frame_id", s), ("blob_id", i32), ("n_px", i32),
        ("n_fragments", i32), ("x_px", f64), ("y_px", f64), ("xw_px", f64), ("yw_px", f64),
        ("angle_deg", f64), ("x0_px", f64), ("y0_px", f64), ("x1_px", f64), ("y1_px", f64),
        ("length_px", f64), ("width_px", f64), ("mean_dnu", f64), ("peak_dnu", f64),
        ("bbox_x0", i32), ("bbox_y0", i32), ("bbox_x1", i32), ("bbox_y1", i32),
        ("touches_edge", b), ("tentative", b),
    ),
    sort_by=("pair_id", "side", "blob_id")))

DIFFERENCE_PAIRS = register(ArtifactType(
    "difference_pairs", "parquet", ("night",), "{night}/difference/difference_pairs.parquet",
    "per pair: differencing status and reason, the left->right star transform and its fit",
    schema=_schema(
        ("pair_id", s), ("left_frame", s, True), ("right_frame", s, True), ("status", s),
        ("reason", s, True), ("mode", s, True), ("transform", s, True), ("scale", f64),
        ("angle_deg", f64), ("tx_px", f64), ("ty_px", f64), ("transform_rms_px", f64),
        ("stars_common", i32), ("n_left", i32), ("n_right", i32), ("needs_rematch", b),
    ),
    sort_by=("pair_id",)))

__all__ += ["CANDIDATES", "DIFFERENCE_PAIRS"]

# --- triangulation, predictions, report (issue 8) ---
# `predictions`: one row per pair and catalog object predicted within a margin of either frame
# (SGP4 at the pair's t_mid; pixels through each frame's calibrated R, the apparent direction
# with light time and diurnal aberration). `triangulation_pairs`: one row per row of `pairs`
# (every pair, whatever happened), status "ok" (ranged; it may hold no detection) or
# "not_ranged" with the reason. `triangulation_matches`: every left/right candidate couple that
# passed the 50 px epipolar test, with what became of it. `report_objects` is the paper's Table 2
# per object; `report_frames` one row per pair and object in both fields or detected.

PREDICTIONS = register(ArtifactType(
    "predictions", "parquet", ("night",), "{night}/predict/predictions.parquet",
    "per pair and catalog object near a field: SGP4 ECEF at t_mid, ranges, predicted pixels "
    "in both calibrated frames, in-field flags",
    schema=_schema(
        ("pair_id", s), ("t_mid", UTC_TS), ("object_id", s), ("name", s), ("orbit_class", s),
        ("x_ecef_km", f64), ("y_ecef_km", f64), ("z_ecef_km", f64),
        ("x_ecef_lt_km", f64), ("y_ecef_lt_km", f64), ("z_ecef_lt_km", f64),
        ("range_left_km", f64), ("range_right_km", f64), ("range_left_lt_km", f64),
        ("x_left_px", f64), ("y_left_px", f64), ("x_right_px", f64), ("y_right_px", f64),
        ("in_left", b), ("in_right", b), ("pointing_left", s), ("pointing_right", s),
    ),
    sort_by=("pair_id", "object_id")))

TRIANGULATION_PAIRS = register(ArtifactType(
    "triangulation_pairs", "parquet", ("night",), "{night}/triangulate/pairs.parquet",
    "per pair: ranged ('ok') or 'not_ranged' with the reason (calibration or differencing "
    "failed on a side, unpaired), candidate and detection counts",
    schema=_schema(
        ("pair_id", s), ("region", s, True), ("t_mid", UTC_TS, True),
        ("left_frame", s, True), ("right_frame", s, True), ("status", s), ("reason", s, True),
        ("n_left", i32), ("n_right", i32), ("n_matches", i32), ("n_detections", i32),
        ("sigma_cal_left_px", f64), ("sigma_cal_right_px", f64),
    ),
    sort_by=("pair_id",)))

TRIANGULATION_MATCHES = register(ArtifactType(
    "triangulation_matches", "parquet", ("night",), "{night}/triangulate/matches.parquet",
    "per left/right candidate couple within the epipolar distance: matched points, method "
    "('axis', 'centroid'), range, sigma, outcome ('detection' or why rejected), identification",
    schema=_schema(
        ("pair_id", s), ("left_blob", i32), ("right_blob", i32),
        ("x_left", f64), ("y_left", f64), ("x_right", f64), ("y_right", f64),
        ("epipolar_dist_px", f64), ("crossing_dist_px", f64), ("axis_angle_deg", f64),
        ("method", s), ("range_left_km", f64), ("range_rl_km", f64), ("sigma_range_km", f64),
        ("outcome", s), ("object_id", s, True), ("ident_left_arcsec", f64),
        ("ident_right_arcsec", f64), ("ident_range_err_km", f64),
    ),
    sort_by=("pair_id", "left_blob", "right_blob")))

REPORT_OBJECTS = register(ArtifactType(
    "report_objects", "parquet", ("night",), "{night}/report/objects.parquet",
    "per catalog object seen in both fields (paper Table 2): span, frames visible and detected, "
    "detection rate, mean predicted and measured range, mean error, mean absolute error",
    schema=_schema(
        ("object_id", s), ("name", s), ("class", s), ("region", s, True),
        ("first_utc", UTC_TS), ("last_utc", UTC_TS), ("span_s", f64),
        ("frames_visible", i32), ("frames_detected", i32), ("detection_rate", f64),
        ("mean_predicted_range_km", f64), ("mean_measured_range_km", f64),
        ("mean_error_km", f64), ("mae_km", f64), ("mean_sigma_km", f64),
    ),
    sort_by=("first_utc", "object_id")))

REPORT_FRAMES = register(ArtifactType(
    "report_frames", "parquet", ("night",), "{night}/report/frames.parquet",
    "per pair and object in both fields or detected: predicted and measured range, error, "
    "sigma; false detections (object_id null) too",
    schema=_schema(
        ("pair_id", s), ("t_mid", UTC_TS), ("object_id", s, True), ("name", s, True),
        ("in_both", b), ("detected", b), ("predicted_range_km", f64),
        ("measured_range_km", f64), ("error_km", f64), ("sigma_range_km", f64),
        ("pair_status", s), ("reason", s, True),
    ),
    sort_by=("pair_id", "object_id")))

REPORT_HTML = register(ArtifactType(
    "report_html", "text", ("night",), "{night}/report/report.html",
    "the night report: Table 2, range against time per object (Figs. 16-18), example "
    "detections, calibration quality, failures; self-contained (images embedded)"))

REPORT_OBJECTS_CSV = register(ArtifactType(
    "report_objects_csv", "text", ("night",), "{night}/report/objects.csv",
    "report_objects as CSV"))

REPORT_FRAMES_CSV = register(ArtifactType(
    "report_frames_csv", "text", ("night",), "{night}/report/frames.csv",
    "report_frames as CSV"))

__all__ += ["PREDICTIONS", "TRIANGULATION_PAIRS", "TRIANGULATION_MATCHES", "REPORT_OBJECTS",
            "REPORT_FRAMES", "REPORT_HTML", "REPORT_OBJECTS_CSV", "REPORT_FRAMES_CSV"]

# --- merging the stations' archives (issue 7) ---
# One row per file a merge looked at, merges appended in order (merge_seq); status "copied",
# "identical" (already there, same bytes), "extended" (a capture log that grew: the old rows
# are its first rows), "conflict" (a different file is there: never overwritten), "invalid"
# (a hash or a frame that does not verify: not copied), "skipped" (not night data: stage
# outputs are re-made by `skyrange run`), "combined" (night.toml: stations united).

MERGE_LOG = register(ArtifactType(
    "merge_log", "parquet", ("night",), "{night}/merge_log.parquet",
    "every file each merge of a station's archive into the night looked at, with its sha256, "
    "status and the reason",
    schema=_schema(
        ("merge_seq", i64), ("merged_utc", UTC_TS), ("source", s), ("path", s),
        ("station", s, True), ("sha256", s, True), ("status", s), ("detail", s, True),
    ),
    sort_by=("merge_seq", "path")))

__all__ += ["MERGE_LOG"]

# --- the retry of a pair with too many candidates (issues 4/5; paper Sec. 5, last paragraph) ---
# The `rematch` stage runs after `difference`: for each pair that differencing marked
# `needs_rematch`, it re-matches the stars of both frames cold (whole parameter space, no prior)
# and re-differences the pair once. Its outputs are the night's FINAL tables, what the later
# stages read: the first tables with the retried frames' and pairs' rows replaced (same schemas;
# a retried frame's calibration has run_id "rematch"). `difference_pairs_final` is
# `difference_pairs` with `retried` (a retry was made), `first_status`/`first_reason` (the first
# differencing's); `status`/`reason` say how the pair ended.

CALIBRATIONS_FINAL = register(ArtifactType(
    "calibrations_final", "parquet", ("night",), "{night}/rematch/calibrations.parquet",
    "calibrations after the retry: frames of pairs with too many candidates re-matched cold",
    schema=CALIBRATIONS.schema, sort_by=CALIBRATIONS.sort_by))

STAR_MATCHES_FINAL = register(ArtifactType(
    "star_matches_final", "parquet", ("night",), "{night}/rematch/star_matches.parquet",
    "star_matches after the retry (the cold re-match's for the retried frames)",
    schema=STAR_MATCHES.schema, sort_by=STAR_MATCHES.sort_by))

CANDIDATES_FINAL = register(ArtifactType(
    "candidates_final", "parquet", ("night",), "{night}/rematch/candidates.parquet",
    "candidates after the retry (the re-differencing's for the retried pairs)",
    schema=CANDIDATES.schema, sort_by=CANDIDATES.sort_by))

DIFFERENCE_PAIRS_FINAL = register(ArtifactType(
    "difference_pairs_final", "parquet", ("night",), "{night}/rematch/difference_pairs.parquet",
    "per pair: the final differencing status, whether it was retried after a cold re-match, "
    "and the first status",
    schema=pa.schema(list(DIFFERENCE_PAIRS.schema) + [
        pa.field("retried", b, nullable=False), pa.field("first_status", s, nullable=False),
        pa.field("first_reason", s, nullable=True)]),
    sort_by=DIFFERENCE_PAIRS.sort_by))

__all__ += ["CALIBRATIONS_FINAL", "STAR_MATCHES_FINAL", "CANDIDATES_FINAL",
            "DIFFERENCE_PAIRS_FINAL"]

# --- the focal length from a night's calibrated frames (issue 17; paper Sec. 3.2, eq. 1-3) ---
# The `focal` stage (on demand: `skyrange run NIGHT --stage focal`) writes one row per station
# of the manifest in `focal_stations`: status "ok" with the three estimates (the star pairs'
# l / tan(theta) of eq. 1, the same pairs solved for a pinhole camera, the joint least squares
# of one f and one R per frame), "no_frames" (no calibrated frame with enough used stars) or
# "failed" (the joint fit refused its stars), with the reason; and a Fig. 3-like PNG per station
# estimated. `manifest_changes` records every change a command made to night.toml (`skyrange
# calibrate focal --night N --write-manifest`): one row per key changed, changes numbered in
# order, with the output the new value came from.

FOCAL_STATIONS = register(ArtifactType(
    "focal_stations", "parquet", ("night",), "{night}/focal/stations.parquet",
    "per station: the focal length from the star pairs of its calibrated frames (eq. 1-3, "
    "median, mean, std, clipped mean), the pinhole pairs, the joint least squares (f +/- "
    "sigma, frame scatter, rms), the manifest's and the calibrations' focal_px; or why none",
    schema=_schema(
        ("station", s), ("status", s), ("reason", s, True), ("frames", i32),
        ("manifest_px", f64), ("calibrations_px", f64), ("truth_px", f64), ("pairs", i64),
        ("pairs_median_px", f64), ("pairs_mean_px", f64), ("pairs_std_px", f64),
        ("pairs_robust_px", f64), ("pinhole_median_px", f64), ("pinhole_mean_px", f64),
        ("pinhole_std_px", f64), ("pinhole_robust_px", f64), ("joint_focal_px", f64),
        ("joint_sigma_px", f64), ("joint_frame_scatter_px", f64), ("joint_rms_px", f64),
        ("joint_stars", i64), ("joint_rejected", i64),
    ),
    sort_by=("station",)))

FOCAL_FIGURE = register(ArtifactType(
    "focal_figure", "binary", ("night", "station", "ext"),
    "{night}/focal/figures/{station}.{ext}",
    "a station's pair focal lengths and their median, the single-frame and joint least-squares "
    "values (like the paper's Fig. 3), PNG"))

MANIFEST_CHANGES = register(ArtifactType(
    "manifest_changes", "parquet", ("night",), "{night}/manifest_changes.parquet",
    "every change a command made to night.toml: change number, time, command, key, old and new "
    "value (TOML), the output the new value came from and its sha256",
    schema=_schema(
        ("change_seq", i64), ("changed_utc", UTC_TS), ("command", s), ("key", s),
        ("station", s, True), ("old_value", s, True), ("new_value", s, True),
        ("source", s, True), ("source_sha256", s, True),
    ),
    sort_by=("change_seq", "key")))

__all__ += ["FOCAL_STATIONS", "FOCAL_FIGURE", "MANIFEST_CHANGES"]

# --- the night's plan (issue 20; `skyrange plan`, pipelines/plan) ---
# Written by the plan command, outside the pipeline, beside the regions and schedule it puts in
# night.toml; the report shows them when they exist.

PLAN_WINDOWS = register(ArtifactType(
    "plan_windows", "parquet", ("night",), "{night}/plan/windows.parquet",
    "per planned visit and object caught: region, start and end, lowest elevation at both "
    "stations, highest Sun elevation, nearest Moon, sunlit fraction, mean ranges, estimated "
    "magnitude and brightness class",
    schema=_schema(
        ("visit", i32), ("object_id", s), ("name", s), ("class", s), ("region", s),
        ("start_utc", s), ("end_utc", s), ("duration_s", f64), ("frames", i32),
        ("elevation_left_deg", f64), ("elevation_right_deg", f64),
        ("sun_elevation_deg", f64), ("moon_deg", f64), ("sunlit", f64),
        ("range_left_km", f64), ("range_right_km", f64), ("magnitude", f64),
        ("brightness", s),
    ),
    sort_by=("visit", "start_utc", "object_id")))

PLAN_CHART = register(ArtifactType(
    "plan_chart", "binary", ("night", "ext"), "{night}/plan/sky_chart.{ext}",
    "the plan's sky chart (alt-az from the left station: elevation limits, fields, tracks)"))

PLAN_RECORD = register(ArtifactType(
    "plan_record", "text", ("night",), "{night}/plan/plan.json",
    "what the plan command did: its inputs (element-set file and sha256, targets, times, "
    "conditions), every strategy's score, the regions and schedule it wrote and what they "
    "replaced"))

__all__ += ["PLAN_WINDOWS", "PLAN_CHART", "PLAN_RECORD"]

# --- tracks (issue 18) ---
# One object over one pass: the tracks stage links the detections of consecutive pairs of a
# region by their motion (algorithms/tracks). object_id: the identified object's catalog
# number, or an uncorrelated track's own number (90000 up, by start time, skipping the night's
# element sets); null for an uncorrelated track too short to number (status "short").

TRACKS = register(ArtifactType(
    "tracks", "parquet", ("night",), "{night}/tracks/tracks.parquet",
    "one row per track (one object, one pass): its catalog or own number, whether it is "
    "correlated with the catalog, region, detections, time span, status and reason",
    schema=_schema(
        ("track_id", s), ("object_id", s, True), ("correlated", b), ("region", s),
        ("n_detections", i32), ("t_start", UTC_TS), ("t_end", UTC_TS), ("status", s),
        ("reason", s, True),
    ),
    sort_by=("track_id",)))

TRACK_DETECTIONS = register(ArtifactType(
    "track_detections", "parquet", ("night",), "{night}/tracks/detections.parquet",
    "one row per detection in a track: the detection's key in detections (pair_id, x_left, "
    "y_left), its t_obs and its own identification",
    schema=_schema(
        ("track_id", s), ("pair_id", s), ("x_left", f64), ("y_left", f64),
        ("t_obs", UTC_TS), ("object_id", s, True),
    ),
    sort_by=("track_id", "t_obs")))

__all__ += ["TRACKS", "TRACK_DETECTIONS"]

# --- orbits (issue 18) ---
# The orbits stage (stages/orbits) fits each track's detections. Orbit states are GCRS, used
# as EME2000 (the frame bias, ~0.02", is below the data).

ORBITS = register(ArtifactType(
    "orbits", "parquet", ("night",), "{night}/orbits/orbits.parquet",
    "one row per track: the fitted orbit's epoch state (GCRS = EME2000, km and km/s) and its "
    "6x6 covariance (row-major), the fit's weighted rms and 3-D rms against the triangulated "
    "positions, the SGP4 element set fitted to it, and for an identified track its radial / "
    "in-track / cross-track rms against the catalog element set over the pass",
    schema=_schema(
        ("track_id", s), ("object_id", s), ("correlated", b), ("status", s),
        ("reason", s, True), ("epoch", UTC_TS, True),
        ("x_km", f64, True), ("y_km", f64, True), ("z_km", f64, True),
        ("vx_km_s", f64, True), ("vy_km_s", f64, True), ("vz_km_s", f64, True),
        ("covariance", pa.list_(f64), True), ("n_obs", i32), ("rms_weighted", f64, True),
        ("rms_3d_km", f64, True), ("tle_line1", s, True), ("tle_line2", s, True),
        ("cat_radial_rms_km", f64, True), ("cat_intrack_rms_km", f64, True),
        ("cat_crosstrack_rms_km", f64, True), ("flag", s, True),
    ),
    sort_by=("track_id",)))

ORBIT_RESIDUALS = register(ArtifactType(
    "orbit_residuals", "parquet", ("night",), "{night}/orbits/residuals.parquet",
    "one row per detection (pair_id, x_left, y_left: its key in detections) and station of a "
    "fitted track: orbit minus measured RA (times cos Dec) and Dec [arcsec] and range [km], "
    "the same over their sigmas, the orbit minus the triangulated position (GCRS axes, km), "
    "and whether the fit used the detection (false: rejected as an outlier)",
    schema=_schema(
        ("track_id", s), ("pair_id", s), ("x_left", f64), ("y_left", f64), ("t_obs", UTC_TS),
        ("station", s), ("d_ra_arcsec", f64, True), ("d_dec_arcsec", f64, True),
        ("d_range_km", f64, True),
        ("z_ra", f64, True), ("z_dec", f64, True), ("z_range", f64, True),
        ("dx_km", f64), ("dy_km", f64), ("dz_km", f64), ("used", b),
    ),
    sort_by=("track_id", "t_obs", "station", "x_left", "y_left")))

__all__ += ["ORBITS", "ORBIT_RESIDUALS"]

# `skyrange export NIGHT --format iod|tdm|oem|tle` writes here unless --out says elsewhere
# (pipelines/commands/export.py): files for other tools, made from the tables above, not read
# by any stage. `object` is "all" for an export of every object, else the one --object chose.

EXPORT_IOD = register(ArtifactType(
    "export_iod", "text", ("night", "station", "object"),
    "{night}/exports/iod/{station}_{object}.iod",
    "a station's positions as IOD lines (SeeSat-L; angle format 2, epoch J2000), one line per "
    "detection of the tracks exported"))

EXPORT_TDM = register(ArtifactType(
    "export_tdm", "text", ("night", "station", "track"),
    "{night}/exports/tdm/{track}_{station}.tdm",
    "a track seen from one station as a CCSDS TDM 2.0 (KVN): RA/Dec (EME2000) and the "
    "triangulated range (km) at each detection's time"))

EXPORT_OEM = register(ArtifactType(
    "export_oem", "text", ("night", "track"), "{night}/exports/oem/{track}.oem",
    "a track's fitted orbit as a CCSDS OEM 2.0 (KVN): EME2000 states and the covariance"))

EXPORT_TLE = register(ArtifactType(
    "export_tle", "text", ("night", "object"), "{night}/exports/tle/{object}.tle",
    "the fitted SGP4 element sets of the exported tracks, three lines each (name line first)"))

__all__ += ["EXPORT_IOD", "EXPORT_TDM", "EXPORT_OEM", "EXPORT_TLE"]
