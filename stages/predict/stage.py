"""The ``predict`` stage: the night's element sets at every pair (paper Sec. 7, "predicted
range"; see the package docstring).

Its connections and Config come first; then the get-run-put wrapper: ``run_night`` gets the
element sets, pairs and calibrations through the StageIO, places each pair's frames
(:func:`algorithms.ephemeris.pair_cameras`), predicts (:func:`algorithms.ephemeris.
predict_pairs`; both without I/O) and puts the ``predictions`` table.
"""

from __future__ import annotations

from dataclasses import dataclass

from algorithms.ephemeris import PairCameras, pair_cameras, predict_pairs, why_no_prediction
from geometry import Station, orbit_class, parse_tles

from ..base import Connection, Stage, param, register_stage

__all__ = ["PredictConfig", "PredictStage", "orbit_class", "predict_pairs", "PairCameras"]


@dataclass(frozen=True)
class PredictConfig:
    margin_px: float = param(150.0, "predictions are kept for objects within this distance "
                                    "outside either frame [px]")
    block_pairs: int = param(24, "pairs per propagation block (the prefilter's time step)")


@register_stage
class PredictStage(Stage):
    """SGP4 predictions for every pair: ECEF, ranges, pixels in both calibrated frames."""

    name = "predict"
    version = "2"
    needs_stereo = True
    inputs = {
        "manifest": Connection("night_manifest", "stations, image sizes", prerequisite=True),
        "tle": Connection(
            "tle", "the night's element sets", prerequisite=True,
            missing="no element sets ({path} not found): without predictions, detections are "
                    "not identified and the report has no range comparison (Table 2); to "
                    "have them, put the night's two-line element sets there (a new night "
                    "takes them at ingest: `skyrange ingest FOLDER --night {night} --tle "
                    "FILE`)"),
        "pairs": Connection("pairs", "the stereo pairs and their mid-exposure"),
        "calibrations": Connection("calibrations", "R, f per frame (pixels, in-field flags)",
                                   optional=True),
        "calibrations_final": Connection("calibrations_final", "calibrations after the retry "
                                         "of pairs with too many candidates (rematch stage): "
                                         "used instead of calibrations when present",
                                         optional=True),
    }
    outputs = {"predictions": Connection("predictions", "per pair and object near a field")}
    Config = PredictConfig

    def run_night(self, io) -> None:
        # get
        manifest = io.manifest
        errors: list = []
        tles = parse_tles(io.read_one("tle"), source=manifest.tle_file or "tle.txt",
                          strict=False, errors=errors)
        for err in errors:
            io.warn(f"skipped element set: {err}")
        pairs = io.read_one("pairs").to_pandas()
        pairs = pairs[pairs.status == "paired"].sort_values("pair_id")
        refs = io.refs("calibrations_final") or io.refs("calibrations")
        cals = io.read(refs[0]).to_pandas() if refs else None
        # run
        items = pair_cameras(pairs, cals, manifest)
        o_l, o_r = (Station(st.id, st.lat_deg, st.lon_deg, st.height_m).itrs_km
                    for st in (manifest.left, manifest.right))
        table = predict_pairs(tles, items, o_l, o_r, margin_px=self.config.margin_px,
                              block_pairs=self.config.block_pairs)
        # put
        if table.empty and (problem := why_no_prediction(tles, items, manifest.tle_file,
                                                         self.config.margin_px)):
            io.warn(problem)
        io.write("predictions", table)
