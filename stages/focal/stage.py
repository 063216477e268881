"""The ``focal`` stage: each camera's focal length from a night's calibrated frames (Sec. 3.2).

It reads what the ``calibrate`` stage made (the used stars of every calibrated frame, their
refined pixels and catalog directions) and writes, per station of the manifest, the paper's
eq. 1-3 estimate over the star pairs, its pinhole generalisation and the joint least squares
(:mod:`algorithms.focal.joint`) as one row of ``focal_stations``, and a Fig. 3-like PNG
(``focal_figure``); the report shows them when they are there.

On demand (:attr:`~stages.base.Stage.on_demand`): a night's run does not start it, since the
focal length is calibrated once per camera, not every night; ``skyrange run NIGHT --stage
focal`` does, and the night's later runs keep it current. ``skyrange calibrate focal --night
NIGHT --write-manifest`` applies its joint values to night.toml, saying and recording what
changed.

Its connections and Config come first; then the get-run-put wrapper: ``run_night`` gets the
calibrations, star matches, reference stars and truth through the StageIO,
:func:`algorithms.focal.night_focal` (no I/O) estimates, and ``run_night`` puts the table and
the figures.
"""

from __future__ import annotations

from algorithms.focal import (
    FocalConfig,
    NoEstimate,
    StationFocal,
    figure_title,
    manifest_observers,
    night_focal,
    station_focal_png,
    stations_table,
    truth_focal,
)

from ..base import Connection, Stage, register_stage

__all__ = ["FocalConfig", "FocalStage", "NoEstimate", "figure_title", "manifest_observers",
           "night_focal", "stations_table", "truth_focal"]


@register_stage
class FocalStage(Stage):
    """Each camera's focal length from the star pairs of the night's calibrated frames."""

    name = "focal"
    version = "1"
    on_demand = True
    inputs = {
        "manifest": Connection("night_manifest", "the stations (observers) and the focal_px "
                                                 "of their cameras", prerequisite=True),
        "calibrations": Connection("calibrations", "the calibrated frames: R, f, principal "
                                                   "point, mid-exposure, region"),
        "matches": Connection("star_matches", "the used stars of each frame: refined pixels"),
        "reference_stars": Connection("reference_stars", "the catalog directions of the "
                                                         "matched stars", optional=True,
                                      needs_producer=True),
        "truth": Connection("truth_frames", "a simulated night's true focal length, drawn on "
                                            "the figures", prerequisite=True, optional=True),
    }
    outputs = {
        "stations": Connection("focal_stations", "per station: the estimates, or why none"),
        "figures": Connection("focal_figure", "per station estimated: Fig. 3-like PNG"),
    }
    Config = FocalConfig

    def run_night(self, io) -> None:
        # get
        manifest = io.manifest
        cal = io.read_one("calibrations").to_pandas()
        matches = io.read_one("matches").to_pandas()
        refs = _reference_stars(io, cal)
        truth_refs = io.refs("truth")
        truth = truth_focal(io.read(truth_refs[0]).to_pandas() if truth_refs else None)
        # run
        results = night_focal(cal, matches, refs, manifest_observers(manifest), self.config)
        # put
        io.write("stations", stations_table(results, manifest, truth))
        for st, r in results.items():
            if isinstance(r, StationFocal):
                png = station_focal_png(r, manifest_px=manifest.station(st).camera.focal_px,
                                        truth_px=truth.get(st), title=figure_title(io.night, r))
                io.write("figures", png, station=st, ext="png")
        if not any(isinstance(r, StationFocal) for r in results.values()):
            io.warn(f"night {io.night}: no station has a focal estimate ("
                    + "; ".join(f"{st}: {r.reason}" for st, r in results.items()) + ")")


def _reference_stars(io, cal) -> dict:
    """The reference stars of each region with a calibrated frame, by region."""
    refs = {}
    for region in sorted(set(cal.loc[cal.status == "ok", "region"].dropna())):
        found = io.refs("reference_stars", region=region)
        if found:
            refs[region] = io.read(found[0]).to_pandas()
    return refs
